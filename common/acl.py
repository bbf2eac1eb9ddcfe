"""The router's access control, generated from the rights in common/topics.py: default deny, one rule
set per role allowing exactly its puts, subscriptions, queryables, queries and liveliness.

A role's right becomes Zenoh ACL messages on both sides of the router. Ingress is what the role's
client sends to the router, egress what the router sends to it: a subscriber must also be allowed to
receive the puts (egress put), a publisher to hear of subscribers (egress declare_subscriber: a
client publishes only where someone listens), a querier to receive replies, a queryable to receive
queries. Subjects are certificate common names and/or user names, never ZIDs (not authenticated).
"""
from __future__ import annotations

from common import keys, topics

# right -> (ingress messages, egress messages)
MESSAGES = {
    "put": (("put",), ("declare_subscriber",)),
    "sub": (("declare_subscriber",), ("put",)),
    "serve": (("declare_queryable", "reply"), ("query",)),
    "ask": (("query",), ("reply", "declare_queryable")),
    "token": (("liveliness_token",), ()),
    "watch": (("declare_liveliness_subscriber", "liveliness_query"), ("liveliness_token",)),
}


def role_rights(role: str, vehicle: str) -> dict[str, list[str]]:
    """Right -> the key expressions `role` holds it on, for one vehicle."""
    out: dict[str, list[str]] = {v: [] for v in MESSAGES}
    for topic in topics.TOPICS:
        for verb in topics.VERBS:
            if topics.allowed(role, verb, topic):
                out[verb].append(keys.key(vehicle, topic))
    if role in topics.SERVICES:
        out["serve"].append(keys.stats(vehicle, role))
        out["token"].append(keys.alive(vehicle, role))
        # its own only: the container's healthcheck asks the service itself (`skyservo health`)
        out["ask"].append(keys.stats(vehicle, role))
    if role == topics.OBSERVER:
        out["ask"] += [keys.stats(vehicle, s) for s in topics.SERVICES + (topics.ROUTER,)]
        out["watch"].append(keys.alive_prefix(vehicle))
    return {v: ks for v, ks in out.items() if ks}


def access_control(identities: dict[str, str], vehicles: list[str]) -> dict:
    """The `access_control` section of a router config. identities: name -> role; a client is that
    identity when its certificate's common name and its user name are both the name."""
    rules, policies = [], []
    for role in sorted(set(identities.values())):
        ids = []
        for vehicle in vehicles:
            for verb, exprs in role_rights(role, vehicle).items():
                for flow, messages in zip(("ingress", "egress"), MESSAGES[verb], strict=True):
                    if not messages:
                        continue
                    rid = f"{role}.{vehicle}.{verb}.{flow}"
                    rules.append({"id": rid, "messages": list(messages), "flows": [flow],
                                  "permission": "allow", "key_exprs": exprs})
                    ids.append(rid)
        if ids:  # a role with no rights (monitor) is a subject without a policy: authenticated, allowed nothing
            policies.append({"id": role, "rules": ids, "subjects": [n for n, r in identities.items() if r == role]})
    subj = [{"id": n, "cert_common_names": [n], "usernames": [n]} for n in identities]
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subj, "policies": policies}


def rights_table() -> str:
    """The roles x keys x rights table of docs/security.md, as markdown."""
    roles = list(topics.ROLES)
    head = "| key (`skyservo/VEHICLE/...`) | " + " | ".join(roles) + " |"
    lines = [head, "|---" * (len(roles) + 1) + "|"]
    for name, topic in topics.TOPICS.items():
        cells = [", ".join(v for v in topics.VERBS if topics.allowed(role, v, name)) for role in roles]
        lines.append(f"| `{topic.key}` | " + " | ".join(cells) + " |")
    lines.append("| `<service>/stats` | " + " | ".join("serve, ask (own)" if r in topics.SERVICES else
                                                      "ask" if r == topics.OBSERVER else "" for r in roles) + " |")
    lines.append("| `alive/<service>` | " + " | ".join("token (own)" if r in topics.SERVICES else
                                                     "watch" if r == topics.OBSERVER else "" for r in roles) + " |")
    return "\n".join(lines)
