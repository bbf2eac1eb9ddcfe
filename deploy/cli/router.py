"""`skyservo router | secrets`: a Zenoh router as a process, and the credentials it checks."""
from __future__ import annotations

from pathlib import Path


def _router(args, _cfg) -> int:
    from deploy.stack.router import run
    return run(args)


def _secrets(args, _cfg) -> int:
    from deploy.security.secrets import run
    return run(args)


def add_parsers(sub) -> dict:
    """Register router and secrets; returns each command's function."""
    from deploy.stack.router import add_arguments as router_arguments
    router_arguments(sub.add_parser("router", help="run only the Zenoh router"))
    sec = sub.add_parser("secrets", help="credentials for Zenoh: a CA, per-role certificates, keys, passwords, "
                         "the router's access control and one client config per role")
    secsub = sec.add_subparsers(dest="secrets_cmd", required=True)
    si = secsub.add_parser("init", help="make (or complete) a secrets folder; never overwrites keys without --force")
    si.add_argument("dir", type=Path, help="folder to write (created 0700): router.json5, <identity>.json5, "
                    "certificates, keys, passwords.txt")
    si.add_argument("--endpoint", default="tls/127.0.0.1:7447", help="the router endpoint the clients connect to, "
                    "tls/HOST:PORT; HOST goes into the router certificate (default: %(default)s)")
    si.add_argument("--listen", help="the router's listen endpoint (default: --endpoint), e.g. tls/0.0.0.0:7447")
    si.add_argument("--roles", nargs="*", default=[], metavar="NAME=ROLE",
                    help="extra identities beside one per role, e.g. alice=operator groundstation=operator")
    si.add_argument("--vehicle", dest="vehicles", action="append", metavar="ID",
                    help="vehicle id the rules cover (repeatable; default: the config's, uav1)")
    si.add_argument("--san", action="append", default=[], metavar="HOST", help="another name or IP address the "
                    "router is reached by (repeatable)")
    si.add_argument("--installed-at", type=Path, metavar="PATH", help="where the processes will read the files "
                    "(a container's /run/secrets, the vehicle's /etc/skyservo/secrets), if not DIR itself")
    si.add_argument("--force", action="store_true", help="new CA, keys and passwords for everyone")
    secsub.add_parser("table", help="print the roles x keys x rights table (markdown)")
    return {"router": _router, "secrets": _secrets}
