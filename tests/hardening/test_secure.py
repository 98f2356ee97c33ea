"""The secure profile against a real zenoh router: authentication, ACL per service, TLS trust.

The router runs in a thread of this process (zenoh-python in router mode) on a free port;
every client is a real zenoh session made from the profile's own client config files.
What zenoh does, as observed with 1.10: a session whose usrpwd credentials are missing or
wrong, or whose TLS trust does not accept the router's certificate, fails to open
(`zenoh.open` raises ZError "Unable to connect"); a put the ACL denies is dropped by the
router silently, so the publisher sees no error and subscribers see nothing.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from services.bus.router import run_router
from services.bus.secure import (
    SecureProfile,
    SecureProfileError,
    client_config_dict,
    load_secure_profile,
    make_certificates,
    make_secure_profile,
    run_with_profile,
)
from tests.netutil import free_port, wait_listening, wait_until

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[2]
TIMEOUT_S = 10.0


@pytest.fixture(scope="module")
def profile(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SecureProfile]:
    """A fresh profile and its router running in a thread for the whole module."""
    port = free_port()
    prof = make_secure_profile(tmp_path_factory.mktemp("secure"), endpoint=f"tls/127.0.0.1:{port}")
    stop = threading.Event()
    thread = threading.Thread(target=run_router, args=(zenoh.Config.from_file(str(prof.router_config)), stop),
                              daemon=True)
    thread.start()
    wait_listening("127.0.0.1", port, TIMEOUT_S)
    yield prof
    stop.set()
    thread.join(TIMEOUT_S)


def open_as(prof: SecureProfile, service: str) -> zenoh.Session:
    return zenoh.open(zenoh.Config.from_file(str(prof.client_config(service))))


def open_with(tmp_path: Path, name: str, conf: dict) -> zenoh.Session:
    path = tmp_path / f"{name}.json5"
    path.write_text(json.dumps(conf))
    return zenoh.open(zenoh.Config.from_file(str(path)))


class Inbox:
    """Payloads a subscriber received, by key."""

    def __init__(self) -> None:
        self.items: list[tuple[str, bytes]] = []
        self.lock = threading.Lock()

    def __call__(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.items.append((str(sample.key_expr), sample.payload.to_bytes()))

    def payloads(self, key: str) -> list[bytes]:
        with self.lock:
            return [p for k, p in self.items if k == key]


def put_until_heard(session: zenoh.Session, key: str, payload: bytes, inbox: Inbox, what: str) -> None:
    """Put again and again until ``inbox`` has something on ``key`` (routes take a moment to settle)."""

    def heard() -> bool:
        session.put(key, payload)
        return bool(inbox.payloads(key))

    wait_until(heard, TIMEOUT_S, what, poll_s=0.05)


def test_profile_files_are_private_and_reloadable(profile: SecureProfile) -> None:
    again = load_secure_profile(profile.directory)
    assert again == profile
    for path in (profile.credentials_file, profile.router_config, *profile.client_configs.values()):
        assert path.stat().st_mode & 0o077 == 0, f"{path.name} is readable by others"
    with pytest.raises(SecureProfileError, match="no user for service 'intruder'"):
        profile.client_config("intruder")


def test_load_of_a_folder_without_profile_names_the_file(tmp_path: Path) -> None:
    with pytest.raises(SecureProfileError, match="profile.json: not a secure profile"):
        load_secure_profile(tmp_path)


def test_client_without_or_with_wrong_credentials_cannot_open_a_session(profile: SecureProfile,
                                                                         tmp_path: Path) -> None:
    anonymous = client_config_dict(profile.endpoint, profile.ca_certificate, None, None)
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        open_with(tmp_path, "anonymous", anonymous)
    wrong = client_config_dict(profile.endpoint, profile.ca_certificate, "planner", "not-the-password")
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        open_with(tmp_path, "wrong", wrong)
    # The same trust with the planner's real password opens: the refusals above were the credentials.
    open_as(profile, "planner").close()


def test_mocap_cannot_command_the_robot_but_the_planner_can(profile: SecureProfile) -> None:
    bridge, recorder, mocap, planner = (open_as(profile, s)
                                        for s in ("bridge", "recorder", "mocap", "planner"))
    try:
        at_bridge, at_recorder = Inbox(), Inbox()
        bridge.declare_subscriber("tamp/robot/command", at_bridge)
        recorder.declare_subscriber("tamp/**", at_recorder)
        # Routing is up once a put mocap may make reaches the recorder.
        put_until_heard(mocap, "tamp/world/state", b"ready", at_recorder,
                        "mocap's allowed put on tamp/world/state at the recorder")
        mocap.put("tamp/robot/command", b"mocap says drive")
        mocap.put("tamp/world/event", b"after")   # same session, same router link: arrives after the command
        wait_until(lambda: at_recorder.payloads("tamp/world/event"), TIMEOUT_S, "mocap's marker put")
        put_until_heard(planner, "tamp/robot/command", b"planner says drive", at_bridge,
                        "the planner's command at the bridge")
        assert b"mocap says drive" not in at_bridge.payloads("tamp/robot/command")
        assert b"mocap says drive" not in at_recorder.payloads("tamp/robot/command")
        assert set(at_bridge.payloads("tamp/robot/command")) == {b"planner says drive"}
    finally:
        for session in (bridge, recorder, mocap, planner):
            session.close()


def test_a_service_cannot_declare_another_services_health_token(profile: SecureProfile) -> None:
    mocap, planner = open_as(profile, "mocap"), open_as(profile, "planner")
    try:
        # Keep the tokens referenced: a dropped token is undeclared.
        spoof = mocap.liveliness().declare_token("tamp/health/bridge")   # impersonation: denied
        own = mocap.liveliness().declare_token("tamp/health/mocap")      # its own: allowed

        def alive() -> set[str]:
            replies = planner.liveliness().get("tamp/health/*", timeout=1.0)
            return {str(r.ok.key_expr) for r in replies if r.ok}

        wait_until(lambda: "tamp/health/mocap" in alive(), TIMEOUT_S, "mocap's own token")
        assert "tamp/health/bridge" not in alive()
        spoof.undeclare()
        own.undeclare()
    finally:
        mocap.close()
        planner.close()


def test_recorder_may_subscribe_but_not_publish_on_the_robot_keys(profile: SecureProfile) -> None:
    recorder, bridge = open_as(profile, "recorder"), open_as(profile, "bridge")
    try:
        at_bridge = Inbox()
        bridge.declare_subscriber("tamp/**", at_bridge)
        put_until_heard(recorder, "tamp/drops/recorder", b"{}", at_bridge, "the recorder's own drops key")
        recorder.put("tamp/robot/command", b"recorder says drive")
        recorder.put("tamp/drops/recorder", b"marker")
        wait_until(lambda: b"marker" in at_bridge.payloads("tamp/drops/recorder"), TIMEOUT_S, "the marker")
        assert at_bridge.payloads("tamp/robot/command") == []
    finally:
        recorder.close()
        bridge.close()


def test_tls_with_another_ca_is_refused(profile: SecureProfile, tmp_path: Path) -> None:
    other_ca, _, _ = make_certificates(tmp_path, ("127.0.0.1",), prefix="other-")
    password = dict(line.split(":", 1) for line in profile.credentials_file.read_text().split())["planner"]
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        open_with(tmp_path, "other-ca", client_config_dict(profile.endpoint, other_ca, "planner", password))
    # Plain TCP to the TLS port is no way around it either.
    plain = client_config_dict(profile.endpoint.replace("tls/", "tcp/"), None, "planner", password)
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        open_with(tmp_path, "plain", plain)


def test_run_with_profile_throws_away_or_keeps_and_reuses(tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    seen: list[SecureProfile] = []

    def run(prof: SecureProfile) -> int:
        assert prof.credentials_file.is_file()
        seen.append(prof)
        return 7

    assert run_with_profile(None, None, run) == 7
    assert not seen[-1].directory.exists(), "the throw-away profile outlived the run"
    kept = tmp_path / "kept"
    assert run_with_profile(str(kept), "tls/127.0.0.1:7999", run) == 7
    passwords = seen[-1].credentials_file.read_text()
    assert run_with_profile(str(kept), None, run) == 7
    assert seen[-1].endpoint == "tls/127.0.0.1:7999"
    assert seen[-1].credentials_file.read_text() == passwords   # reused, not remade
    assert run_with_profile(str(kept), "tls/127.0.0.1:8000", run) == 2
    assert "is for tls/127.0.0.1:7999" in capsys.readouterr().err
    assert run_with_profile(None, "tcp/127.0.0.1:7447", run) == 2
    assert "expected tls/<host>:<port>" in capsys.readouterr().err
    assert len(seen) == 3


def test_secure_profile_command_writes_a_deployable_profile_once(tmp_path: Path) -> None:
    def tamp(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "services.cli", "secure-profile", *args], cwd=REPO,
                              capture_output=True, text=True, timeout=60)

    target = tmp_path / "site"
    made = tamp(str(target), "--endpoint", "tls/192.0.2.10:7447", "--name", "workstation")
    assert made.returncode == 0, made.stderr
    prof = load_secure_profile(target)
    assert prof.endpoint == "tls/192.0.2.10:7447"
    san = subprocess.run(["openssl", "x509", "-in", str(target / "router.pem"), "-noout", "-ext",
                          "subjectAltName"], capture_output=True, text=True, check=True).stdout
    assert "IP Address:192.0.2.10" in san and "DNS:workstation" in san
    planner = json.loads((target / "planner.json5").read_text())
    assert planner["connect"]["endpoints"] == ["tls/192.0.2.10:7447"]
    assert "root_ca_certificate_base64" in planner["transport"]["link"]["tls"], "self-contained for another host"
    assert "tamp record ... --config recorder.json5" in made.stdout
    passwords = prof.credentials_file.read_text()
    again = tamp(str(target))
    assert again.returncode == 2 and "already holds a profile" in again.stderr
    assert len(again.stderr.strip().splitlines()) == 1
    assert prof.credentials_file.read_text() == passwords, "an existing profile is never overwritten"
    plain = tamp(str(tmp_path / "other"), "--endpoint", "tcp/127.0.0.1:7447")
    assert plain.returncode == 2 and "must be a tls/HOST:PORT endpoint" in plain.stderr


def test_a_router_started_from_the_profiles_file_alone_listens_where_it_says(tmp_path: Path) -> None:
    """`tamp router --config site/router.json5`, as the README's deployment section says, with no --listen."""
    port = free_port()
    site = tmp_path / "site"
    made = subprocess.run([sys.executable, "-m", "services.cli", "secure-profile", str(site), "--endpoint",
                           f"tls/127.0.0.1:{port}"], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert made.returncode == 0, made.stderr
    router = subprocess.Popen([sys.executable, "-m", "services.cli", "router", "--config", str(site / "router.json5")],
                              cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        wait_listening("127.0.0.1", port, TIMEOUT_S)
        session = zenoh.open(zenoh.Config.from_file(str(site / "planner.json5")))
        session.close()
    finally:
        router.terminate()
        out, _ = router.communicate(timeout=10)
    assert "7447" not in out, out
