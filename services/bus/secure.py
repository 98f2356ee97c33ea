"""The secure deployment profile: TLS, a user and password per service, and deny-by-default access control.

`make_secure_profile(directory)` writes everything an episode needs to run on a
locked-down bus into one folder:

- a self-signed CA and a router certificate for the router's address (the
  ``openssl`` command line makes them: the `cryptography` package is not a
  dependency), so every link is ``tls/...``;
- ``credentials.txt``, the router's user/password dictionary (one random password
  per service, thrown away with the folder);
- ``router.json5``: listens on the TLS endpoint, authenticates every session with
  ``transport/auth/usrpwd`` and applies ``access_control`` with
  ``default_permission: "deny"``; the ACL subjects match on the username of the
  session, which the router knows because usrpwd authenticated it;
- ``<service>.json5`` per service: client mode, the CA to trust (embedded, base64), its user
  and password: one self-contained file to copy to the machine that runs the service.

What the ACL allows (`WRITE_KEYS`): every user may receive anything under tamp/**,
declare subscribers there and see/query liveliness under tamp/health/**; what a
user may *put* is restricted per service (only planner and motion on
tamp/robot/command, only mocap on tamp/mocap/**, tamp/world/** and tamp/viz/**,
the bridge on tamp/robot/state|feedback and tamp/sim/**, mocap and the planner each on its own
tamp/sim/follow/<service> (the lockstep of services.bus.follow), the recorder, the launcher
and the two viewers (``view``: `tamp view --live`, ``foxglove``: `tamp foxglove`) only
on their own log and drops keys, which the viewers do not even use), and each may
declare only its own liveliness token tamp/health/<service>. A denied put is dropped
by the router without an error at the publisher, so a compromised service cannot move
the robot. A late joiner's catching up (services.bus.latest) is a query: every user may
query tamp/**, and a service may answer (declare a queryable, reply) only on the keys
it may write, so a viewer cannot answer for the planner either.
"""

from __future__ import annotations

import base64
import json
import secrets
import subprocess
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from services.kernel import messages as m
from services.kernel.errors import TampError

DEFAULT_SECURE_ENDPOINT = "tls/127.0.0.1:7447"
MANIFEST = "profile.json"
CA_VALID_DAYS = 30

# What each service may put (ingress at the router), besides its own tamp/log/<s> and tamp/drops/<s>.
WRITE_KEYS: dict[str, tuple[str, ...]] = {
    "bridge": (m.ROBOT_STATE.key, m.ROBOT_FEEDBACK.key, m.subtree("sim")),
    "launcher": (),
    "mocap": (m.subtree("mocap"), m.subtree("world"), m.subtree("viz"), m.follow_key("mocap")),
    "motion": (m.MOTION_REPLY.key, m.ROBOT_COMMAND.key),
    "planner": (m.ROBOT_COMMAND.key, m.MOTION_REQUEST.key, m.PLAN.key, m.EPISODE_STATUS.key,
                m.SCENE.key, m.TASK.key, m.follow_key("planner")),
    "recorder": (),
    "foxglove": (),  # read-only: the Foxglove bridge only subscribes (and asks for the latest state)
    "view": (),      # read-only: the live Rerun view, the same
}
SERVICES: tuple[str, ...] = tuple(sorted(WRITE_KEYS))


class SecureProfileError(TampError):
    """The profile could not be made or read; the message says what and where."""


@dataclass(frozen=True)
class SecureProfile:
    """Paths of a secure profile's files (all inside ``directory``)."""

    directory: Path
    endpoint: str
    router_config: Path
    client_configs: dict[str, Path]
    ca_certificate: Path
    credentials_file: Path

    def client_config(self, service: str) -> Path:
        """The client config file of ``service``; a clear error for a service without a user."""
        try:
            return self.client_configs[service]
        except KeyError:
            raise SecureProfileError(f"secure profile {self.directory}: no user for service {service!r} "
                                     f"(users: {', '.join(sorted(self.client_configs))})") from None


def acl_config(write_keys: dict[str, tuple[str, ...]] = WRITE_KEYS) -> dict:
    """The router's ``access_control`` section: deny by default, allow what `WRITE_KEYS` says."""
    receive_kinds = ["put", "delete", "declare_subscriber", "liveliness_token",
                     "declare_liveliness_subscriber", "reply", "query", "declare_queryable"]
    rules: list[dict] = [
        {"id": "receive", "messages": receive_kinds, "flows": ["egress"], "permission": "allow",
         "key_exprs": [m.subtree()]},
        {"id": "subscribe", "messages": ["declare_subscriber"], "flows": ["ingress"], "permission": "allow",
         "key_exprs": [m.subtree()]},
        {"id": "watch_health", "messages": ["liveliness_query", "declare_liveliness_subscriber"],
         "flows": ["ingress"], "permission": "allow", "key_exprs": [f"{m.HEALTH_PREFIX}/**"]},
        {"id": "ask_latest", "messages": ["query"], "flows": ["ingress"], "permission": "allow",
         "key_exprs": [m.subtree()]},
    ]
    subjects: list[dict] = []
    policies: list[dict] = []
    for service in sorted(write_keys):
        keys = sorted({*write_keys[service], m.log_key(service), m.drops_key(service)})
        rules.append({"id": f"{service}_token", "messages": ["liveliness_token"], "flows": ["ingress"],
                      "permission": "allow", "key_exprs": [m.health_key(service)]})
        rules.append({"id": f"{service}_put", "messages": ["put", "declare_queryable", "reply"],
                      "flows": ["ingress"], "permission": "allow", "key_exprs": keys})
        subjects.append({"id": f"{service}_user", "usernames": [service]})
        policies.append({"id": f"{service}_policy", "subjects": [f"{service}_user"],
                         "rules": ["receive", "subscribe", "watch_health", "ask_latest",
                                   f"{service}_token", f"{service}_put"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def _endpoint_host(endpoint: str) -> str:
    proto, _, addr = endpoint.partition("/")
    if proto != "tls" or ":" not in addr:
        raise SecureProfileError(f"secure endpoint {endpoint!r}: expected tls/<host>:<port>")
    return addr.rpartition(":")[0].strip("[]")


def _openssl(args: list[str], where: Path) -> None:
    try:
        done = subprocess.run(["openssl", *args], cwd=where, capture_output=True, text=True, check=False)
    except FileNotFoundError:
        raise SecureProfileError("making TLS certificates needs the openssl command (not on PATH)") from None
    if done.returncode != 0:
        raise SecureProfileError(f"openssl {args[0]} failed: {done.stderr.strip().splitlines()[-1:]}")


def _subject_alt_names(hosts: tuple[str, ...]) -> str:
    """The certificate's names: IP entries for addresses, DNS entries for names, always localhost."""
    names = []
    for host in dict.fromkeys((*hosts, "localhost")):
        is_ip = host.replace(".", "").isdigit() or ":" in host
        names.append(f"IP:{host}" if is_ip else f"DNS:{host}")
    return ",".join(names)


def make_certificates(directory: Path, hosts: tuple[str, ...], *,
                      prefix: str = "") -> tuple[Path, Path, Path]:
    """A throw-away CA and a router certificate valid for ``hosts``: (ca.pem, router.pem, router.key)."""
    ca_key, ca_pem = directory / f"{prefix}ca.key", directory / f"{prefix}ca.pem"
    key, csr = directory / f"{prefix}router.key", directory / f"{prefix}router.csr"
    pem, ext = directory / f"{prefix}router.pem", directory / f"{prefix}router.ext"
    days = str(CA_VALID_DAYS)
    _openssl(["req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", str(ca_key), "-out", str(ca_pem),
              "-days", days, "-subj", "/CN=tamp throw-away CA",
              "-addext", "basicConstraints=critical,CA:TRUE",
              "-addext", "keyUsage=critical,keyCertSign,cRLSign"],
             directory)
    san = _subject_alt_names(hosts)
    ext.write_text(f"basicConstraints=CA:FALSE\nkeyUsage=digitalSignature,keyEncipherment\n"
                   f"extendedKeyUsage=serverAuth\nsubjectAltName={san}\n")
    _openssl(["req", "-newkey", "rsa:2048", "-nodes", "-keyout", str(key), "-out", str(csr),
              "-subj", "/CN=tamp router"], directory)
    _openssl(["x509", "-req", "-in", str(csr), "-CA", str(ca_pem), "-CAkey", str(ca_key), "-CAcreateserial",
              "-out", str(pem), "-days", days, "-extfile", str(ext)], directory)
    for path in (ca_key, key):
        path.chmod(0o600)
    return ca_pem, pem, key


def _write_json5(path: Path, data: dict) -> None:
    # JSON is valid JSON5; zenoh.Config.from_file picks the parser by the .json5 suffix.
    path.write_text(json.dumps(data, indent=2) + "\n")
    path.chmod(0o600)


def make_secure_profile(directory: str | Path, *, endpoint: str = DEFAULT_SECURE_ENDPOINT,
                        services: tuple[str, ...] = SERVICES,
                        router_names: tuple[str, ...] = ()) -> SecureProfile:
    """Write throw-away credentials, certificates and configs into ``directory`` (made if missing).

    router_names: more addresses/names clients may reach the router by (e.g. its address on each
    network when the router listens on 0.0.0.0); the certificate is valid for them too.
    """
    root = Path(directory).resolve()
    host = _endpoint_host(endpoint)
    root.mkdir(parents=True, exist_ok=True)
    ca_pem, cert_pem, cert_key = make_certificates(root, (host, *router_names))
    passwords = {service: secrets.token_urlsafe(24) for service in services}
    credentials = root / "credentials.txt"
    credentials.write_text("".join(f"{user}:{pw}\n" for user, pw in sorted(passwords.items())))
    credentials.chmod(0o600)
    router = root / "router.json5"
    _write_json5(router, {
        "mode": "router",
        "listen": {"endpoints": [endpoint]},
        "connect": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "auth": {"usrpwd": {"dictionary_file": str(credentials)}},
            "link": {"tls": {"listen_certificate": str(cert_pem), "listen_private_key": str(cert_key)}},
        },
        "access_control": acl_config({s: WRITE_KEYS.get(s, ()) for s in services}),
    })
    clients: dict[str, Path] = {}
    for service in sorted(services):
        path = clients[service] = root / f"{service}.json5"
        _write_json5(path, client_config_dict(endpoint, ca_pem, service, passwords[service]))
    manifest = {"endpoint": endpoint, "services": sorted(services)}
    (root / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
    return SecureProfile(directory=root, endpoint=endpoint, router_config=router, client_configs=clients,
                         ca_certificate=ca_pem, credentials_file=credentials)


def client_config_dict(endpoint: str, ca_pem: Path | None, user: str | None, password: str | None) -> dict:
    """A client config connecting to ``endpoint``, trusting ``ca_pem``, as ``user`` (None: anonymous).

    The CA goes into the file itself (``root_ca_certificate_base64``) so the file works on
    another machine without the profile folder next to it.
    """
    conf: dict = {"mode": "client", "connect": {"endpoints": [endpoint]},
                  "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
                  "transport": {}}
    if user is not None:
        conf["transport"]["auth"] = {"usrpwd": {"user": user, "password": password}}
    if ca_pem is not None:
        ca_b64 = base64.b64encode(Path(ca_pem).read_bytes()).decode("ascii")
        conf["transport"]["link"] = {"tls": {"root_ca_certificate_base64": ca_b64}}
    return conf


def load_secure_profile(directory: str | Path) -> SecureProfile:
    """The profile `make_secure_profile` wrote into ``directory`` earlier."""
    root = Path(directory).resolve()
    manifest = root / MANIFEST
    try:
        info = json.loads(manifest.read_text())
        endpoint, services = str(info["endpoint"]), [str(s) for s in info["services"]]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise SecureProfileError(f"{manifest}: not a secure profile ({exc})") from None
    profile = SecureProfile(directory=root, endpoint=endpoint, router_config=root / "router.json5",
                            client_configs={s: root / f"{s}.json5" for s in services},
                            ca_certificate=root / "ca.pem", credentials_file=root / "credentials.txt")
    for path in (profile.router_config, profile.ca_certificate, profile.credentials_file,
                 *profile.client_configs.values()):
        if not path.is_file():
            raise SecureProfileError(f"secure profile {root}: {path.name} is missing")
    return profile


def is_secure_profile(directory: str | Path) -> bool:
    """Whether ``directory`` already holds a profile (so `tamp up --secure-dir` reuses it)."""
    return (Path(directory) / MANIFEST).is_file()


def run_with_profile(secure_dir: str | None, listen: str | None, run: Callable[[SecureProfile], int]) -> int:
    """Call ``run(profile)`` under the profile in ``secure_dir``, a new one there, or a throw-away one.

    A throw-away profile lives in a temporary folder deleted when ``run`` returns, so its
    passwords and keys never outlive the episode. Returns ``run``'s exit code, or 2 (with one
    line on stderr) when the profile is unusable.
    """
    try:
        if secure_dir and is_secure_profile(secure_dir):
            profile = load_secure_profile(secure_dir)
            if listen and listen != profile.endpoint:
                raise SecureProfileError(f"--listen {listen}: the profile in {secure_dir} is for "
                                         f"{profile.endpoint}")
            return run(profile)
        endpoint = listen or DEFAULT_SECURE_ENDPOINT
        if secure_dir:
            return run(make_secure_profile(secure_dir, endpoint=endpoint))
        with tempfile.TemporaryDirectory(prefix="tamp-secure-") as scratch:
            return run(make_secure_profile(scratch, endpoint=endpoint))
    except SecureProfileError as exc:
        print(f"tamp: secure profile: {exc}", file=sys.stderr)
        return 2
