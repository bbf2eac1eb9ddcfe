"""Which identity a client config holds, and what its role may do: the rights the router's generated access
control enforces (common/acl.py). Zenoh tells a client nothing when the router denies it something (a
query gets no reply, a put reaches no one), so a tool asks here to say "identity X may not" instead of
"nothing there".
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import zenoh

from common import acl, topics
from common.diagnose import certificate


@dataclass
class Identity:
    name: str | None  # None: no certificate and no user name (an unauthenticated client)
    role: str | None  # None: not known here (then nothing can be said of its rights)
    note: str = ""  # why it matches no ACL subject, when it does not

    def may(self, right: str, vehicle: str, key: str) -> bool | None:
        """May this identity hold `right` (acl.MESSAGES) on `key`? None when its role is unknown."""
        if self.note:
            return False
        if self.role is None:
            return None
        held = acl.role_rights(self.role, vehicle).get(right, [])
        return any(zenoh.KeyExpr(k).includes(zenoh.KeyExpr(key)) for k in held)


def _get(conf: zenoh.Config, path: str) -> dict:
    got = json.loads(conf.get_json(path))
    return got if isinstance(got, dict) else {}


def identity(conf: zenoh.Config) -> Identity:
    """The identity of a client config: its user name and certificate CN, which the ACL subject needs both
    of; its role from the name, or from the manifest.json that `secrets init` writes beside the certificate."""
    user = _get(conf, "transport/auth/usrpwd").get("user")
    cert = _get(conf, "transport/link/tls").get("connect_certificate")
    cn = (certificate(cert) or {}).get("cn") if cert else None
    if user and cn and user != cn:
        return Identity(cn, None, f"certificate CN {cn} with user {user}: the access control's subjects need both "
                        "to be one identity's, so it matches none")
    name = user or cn
    role = name if name in topics.ROLES else None
    if name and role is None and cert:
        try:
            role = json.loads((Path(cert).parent / "manifest.json").read_text())["identities"].get(name)
        except (OSError, ValueError, KeyError, AttributeError):
            role = None
    return Identity(name, role)
