"""The access control generated from the topic table, the rights table, and the secrets folder."""
import json
import stat
from pathlib import Path

import pytest
import zenoh

from common import acl, keys, topics
from deploy.security.secrets import SecretsError, init

ROOT = Path(__file__).resolve().parents[3]


def test_access_control_is_default_deny_with_one_policy_per_role():
    ac = acl.access_control({r: r for r in topics.ROLES} | {"alice": "operator"}, ["uav7"])
    assert ac["enabled"] and ac["default_permission"] == "deny"
    assert all(r["permission"] == "allow" for r in ac["rules"])
    ids = [r["id"] for r in ac["rules"]]
    assert len(ids) == len(set(ids))
    pol = {p["id"]: p for p in ac["policies"]}
    assert set(pol) == set(topics.ROLES) - {"monitor"} and pol["operator"]["subjects"] == ["operator", "alice"]
    assert "monitor" in {s["id"] for s in ac["subjects"]}  # authenticated, allowed nothing
    subj = {s["id"]: s for s in ac["subjects"]}
    assert subj["alice"] == {"id": "alice", "cert_common_names": ["alice"], "usernames": ["alice"]}
    assert "zids" not in json.dumps(ac)
    rules = {r["id"]: r for r in ac["rules"]}
    ctl_put = rules["control.uav7.put.ingress"]
    assert ctl_put["messages"] == ["put"] and ctl_put["key_exprs"] == [keys.key("uav7", "command")]
    assert rules["vehicle_io.uav7.sub.egress"]["messages"] == ["put"]  # a subscriber must receive the puts
    everything = {k for r in ac["rules"] for k in r["key_exprs"]}
    assert all(k.startswith("skyservo/uav7/") for k in everything)
    puts = {k for r in ac["rules"] if r["id"].startswith("perception.") and "put" in r["messages"]
            and r["flows"] == ["ingress"] for k in r["key_exprs"]}
    assert puts == {keys.key("uav7", "mask"), keys.key("uav7", "flow")}


def test_the_security_page_table_is_the_generated_one():
    page = ROOT / "docs" / "security.md"
    assert acl.rights_table() in page.read_text(), "docs/security.md: paste `skyservo secrets table`"


def test_secrets_init_writes_private_files_that_zenoh_opens_and_keeps_keys(tmp_path):
    d = tmp_path / "s"
    got = init(d, endpoint="tls/router:7447", listen="tls/0.0.0.0:7447", roles=["alice=operator"],
               vehicles=["uav3"], installed_at=Path("/run/secrets"))
    assert got["identities"]["alice"] == "operator" and "router" in got["router_sans"]
    assert stat.S_IMODE(d.stat().st_mode) == 0o700
    for f in d.iterdir():
        private = f.suffix in (".key", ".json5") or f.name == "passwords.txt"
        assert (stat.S_IMODE(f.stat().st_mode) & 0o077 == 0) or not private, f.name
    for name in list(topics.ROLES) + ["alice", "router"]:
        text = (d / f"{name}.json5").read_text()
        zenoh.Config.from_file(str(d / f"{name}.json5"))  # opens as is
        assert "/run/secrets/ca.crt" in text
    client = json.loads("\n".join(ln for ln in (d / "control.json5").read_text().splitlines() if ln[:2] != "//"))
    assert client["connect"]["endpoints"] == ["tls/router:7447"]
    assert client["transport"]["auth"]["usrpwd"]["user"] == "control"
    keys_before = {f.name: f.read_bytes() for f in d.glob("*.key")}
    pw_before = (d / "passwords.txt").read_text()
    again = init(d, endpoint="tls/router:7447", installed_at=Path("/run/secrets"))
    assert "alice" in again["identities"] and "uav3" in again["vehicles"]  # earlier extras stay
    assert {f.name: f.read_bytes() for f in d.glob("*.key")} == keys_before
    assert (d / "passwords.txt").read_text() == pw_before
    init(d, endpoint="tls/router:7447", force=True)
    assert (d / "control.key").read_bytes() != keys_before["control.key"]


@pytest.mark.parametrize("kw, why", [
    ({"endpoint": "tcp/127.0.0.1:7447"}, "must be tls"),
    ({"roles": ["bob=pilot"]}, "unknown role"),
    ({"roles": ["router=operator"]}, "not router"),
    ({"roles": ["../x=operator"]}, "a name is"),
    ({"vehicles": ["a/b"]}, "vehicle id"),
])
def test_secrets_init_refuses(tmp_path, kw, why):
    with pytest.raises(SecretsError, match=why):
        init(tmp_path / "s", **kw)


def test_the_recorder_reads_every_topic_and_holds_no_other_right():
    rights = acl.role_rights("recorder", "uav7")
    assert set(rights) == {"sub"} and len(rights["sub"]) == len(topics.TOPICS)
    assert not any(topics.allowed("recorder", v, t) for t in topics.TOPICS for v in ("put", "serve", "ask"))
