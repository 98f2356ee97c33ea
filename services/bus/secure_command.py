"""`tamp secure-profile DIR`: make a secure profile to deploy on several hosts.

`tamp up --secure` makes a throw-away profile for one episode on one machine; a real
deployment needs the same files made once and copied out: the router config, CA
and credentials stay on the router's host, and each ``<service>.json5`` (which
embeds the CA) goes to the host that runs that service, used with ``--config``.
"""

from __future__ import annotations

import argparse
import sys

from services.bus.secure import DEFAULT_SECURE_ENDPOINT, SecureProfileError, is_secure_profile, make_secure_profile

COMMANDS = {"recorder": "record"}
"""The sub-command of a service user whose name differs from it."""


def run_secure_profile(args: argparse.Namespace) -> int:
    """Write the profile; exit 2 (one line) if DIR already holds one or it cannot be made."""
    if not args.endpoint.startswith("tls/"):
        print(f"tamp secure-profile: --endpoint {args.endpoint}: must be a tls/HOST:PORT endpoint",
              file=sys.stderr)
        return 2
    if is_secure_profile(args.directory):
        print(f"tamp secure-profile: {args.directory} already holds a profile; not overwriting its passwords "
              "(remove it first)", file=sys.stderr)
        return 2
    try:
        profile = make_secure_profile(args.directory, endpoint=args.endpoint, router_names=tuple(args.name))
    except (SecureProfileError, OSError) as exc:
        print(f"tamp secure-profile: {exc}", file=sys.stderr)
        return 2
    print(f"secure profile for {profile.endpoint} in {profile.directory}")
    print(f"  router host: tamp router --config {profile.router_config}  "
          f"(with {profile.ca_certificate.name}, router.pem, router.key, {profile.credentials_file.name})")
    for service, path in sorted(profile.client_configs.items()):
        if service == "launcher":
            print(f"  {service:9s}: tamp up SCENE --secure-dir {profile.directory}  (all on one host)")
        else:
            print(f"  {service:9s}: copy {path.name}; tamp {COMMANDS.get(service, service)} ... --config {path.name}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add `tamp secure-profile`."""
    parser = sub.add_parser("secure-profile", help="make TLS certificates, users and ACL configs for a deployment",
                            description="Write a CA and router certificate, one user and password per service, "
                            "a router config with deny-by-default access control, and a client config per "
                            "service into DIR.")
    parser.add_argument("directory", metavar="DIR", help="folder to write (made if missing; must not hold a profile)")
    parser.add_argument("--endpoint", default=DEFAULT_SECURE_ENDPOINT,
                        help=f"the router's TLS endpoint as clients reach it (default {DEFAULT_SECURE_ENDPOINT})")
    parser.add_argument("--name", action="append", default=[], metavar="HOST",
                        help="another DNS name or IP the router's certificate must be valid for (repeatable)")
    parser.set_defaults(func=run_secure_profile)
