"""The compose stack's files agree with each other and with constraints.txt (no containers run here:
`make compose-test` flies the stack)."""
import re
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[3]
ROLES = ("base", "perception", "sim", "mission")
ROLE_OF = {"mission": "operator", "vehicle_io_mavlink": "vehicle_io"}  # compose service -> Zenoh role


def pins(path: Path) -> dict:
    out = {}
    for line in path.read_text().splitlines():
        m = re.match(r"^([A-Za-z0-9_.-]+)==(\S+)", line.strip())
        if m:
            out[m.group(1).lower()] = m.group(2)
    return out


def test_role_requirements_are_pinned_to_the_constraints():
    constraints = pins(ROOT / "constraints.txt")
    for role in ROLES:
        req = pins(ROOT / "deploy" / "docker" / f"requirements-{role}.txt")
        assert req, role
        for name, version in req.items():
            assert constraints.get(name) == version, (role, name, version, constraints.get(name))
    heavy = {"torch", "matplotlib", "pybullet", "onnxruntime", "opencv-python-headless"}
    assert not heavy & set(pins(ROOT / "deploy" / "docker" / "requirements-base.txt"))
    assert "pybullet" not in pins(ROOT / "deploy" / "docker" / "requirements-perception.txt")


def test_compose_file_services_profiles_and_healthchecks():
    dc = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    svc = dc["services"]
    targets = set(re.findall(r"^FROM \S+ AS (\w+)", (ROOT / "deploy/docker/Dockerfile").read_text(), re.M))
    assert {"router", "sim", "perception", "control", "vehicle_io", "mission"} <= targets
    assert {"router", "sim_bridge", "perception", "control", "vehicle_io", "mission", "vehicle_io_mavlink",
            "camera", "recorder"} == set(svc)
    for name, s in svc.items():
        if name not in ("mission", "recorder"):  # one-shot / a reader holding no liveliness token
            assert "skyservo health" in s["healthcheck"]["test"][1], name
            assert s["restart"] in ("unless-stopped", "on-failure"), name
        if name != "router":
            assert s["depends_on"]["router"]["condition"] == "service_healthy", name
            role = ROLE_OF.get(name, name)
            assert s["environment"]["ZENOH_CONFIG"] == f"/run/secrets/{role}.json5", name
            assert s["secrets"] == ["ca.crt", f"{role}.crt", f"{role}.key", f"{role}.json5"], name  # its own only
            assert "SKYSERVO_ROUTER" not in s["environment"]  # the endpoint is the secrets' tls/router:7447
        if "build" in s:
            assert s["build"]["target"] in targets
    assert svc["sim_bridge"]["profiles"] == ["sim"] and svc["mission"]["profiles"] == ["sim"]
    assert svc["vehicle_io_mavlink"]["profiles"] == ["vehicle"] and svc["camera"]["profiles"] == ["vehicle"]
    assert "profiles" not in svc["router"] and "profiles" not in svc["control"]
    assert svc["recorder"]["profiles"] == ["record"] and "--record" in svc["mission"]["command"]
    assert svc["vehicle_io_mavlink"]["environment"]["SKYSERVO__vehicle_io__backend"] == "mavlink"
    assert "COMPOSE_PROFILES=sim" in (ROOT / ".env").read_text()
    chain = {"router", "perception", "control", "vehicle_io", "vehicle_io_mavlink", "camera"}
    assert {n for n, s in svc.items() if s.get("cpu_shares", 1024) > 1024} == chain  # never the sim, the world


def compose_secrets(tmp_path):
    """What make compose-test makes (deploy/compose/compose_test.sh), in tmp_path."""
    from deploy.security.secrets import init
    init(tmp_path, endpoint="tls/router:7447", listen="tls/0.0.0.0:7447", installed_at=Path("/run/secrets"),
         sans=["localhost"])
    return tmp_path


def test_compose_secrets_are_the_files_secrets_init_writes(tmp_path):
    d = compose_secrets(tmp_path)
    dc = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    declared = dc["secrets"]
    used = {x for s in dc["services"].values() for x in s.get("secrets", [])}
    assert used == set(declared)
    for name, spec in declared.items():
        assert spec["file"] == "${SKYSERVO_SECRETS:-./out/compose/secrets}/" + name
        assert (d / name).is_file(), name
    router = dc["services"]["router"]
    assert router["command"][-2:] == ["--config", "/run/secrets/router.json5"]
    assert {"router.key", "passwords.txt"} <= set(router["secrets"])
    assert "operator.key" not in router["secrets"]
    assert "tls/127.0.0.1:7447" in router["healthcheck"]["test"][1]


def test_compose_settings_load(tmp_path):
    from common import config
    d = compose_secrets(tmp_path)
    cfg = config.load(str(ROOT / "deploy" / "compose" / "skyservo.yaml"),
                      env={"ZENOH_CONFIG": str(d / "control.json5")})
    assert cfg["zenoh"]["router"] == "tls/router:7447" and cfg["timing"]["mode"] == "lockstep"


def test_router_takes_its_config_file(tmp_path):
    import json

    from common.bus import router_config
    d = compose_secrets(tmp_path)
    c = router_config(None, str(d / "router.json5"))
    assert json.loads(c.get_json("listen/endpoints")) == ["tls/0.0.0.0:7447"]
    assert json.loads(c.get_json("mode")) == "router"
    assert json.loads(c.get_json("access_control/default_permission")) == "deny"
    c = router_config("tls/127.0.0.1:1234", str(d / "router.json5"))
    assert json.loads(c.get_json("listen/endpoints")) == ["tls/127.0.0.1:1234"]
    assert json.loads(router_config(None).get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]


def test_every_image_runs_as_the_unprivileged_user():
    """Each role's stage switches to uid 10001 before its CMD (the running images: make compose-test and
    tests/integration/test_image_users.py); compose's user: defaults to the same."""
    stages = re.split(r"^FROM ", (ROOT / "deploy/docker/Dockerfile").read_text(), flags=re.M)
    for stage in stages:
        if "\nCMD " in stage:
            assert re.search(r"^USER 10001:10001\nCMD ", stage, re.M), stage.split()[2]
    dc = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    for name, s in dc["services"].items():
        assert s["user"] == "${SKYSERVO_UID:-10001}:${SKYSERVO_GID:-10001}", name
