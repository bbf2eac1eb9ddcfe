"""The compose stack's files agree with each other and with constraints.txt (no containers run here:
`make compose-test` flies the stack)."""
import re
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[2]
ROLES = ("base", "perception", "sim", "mission")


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
            "camera"} == set(svc)
    for name, s in svc.items():
        if name != "mission":
            assert "skyservo health" in s["healthcheck"]["test"][1], name
            assert s["restart"] in ("unless-stopped", "on-failure"), name
        if name != "router":
            assert s["depends_on"]["router"]["condition"] == "service_healthy", name
            assert s["environment"]["SKYSERVO_ROUTER"] == "tcp/router:7447"
        if "build" in s:
            assert s["build"]["target"] in targets
    assert svc["sim_bridge"]["profiles"] == ["sim"] and svc["mission"]["profiles"] == ["sim"]
    assert svc["vehicle_io_mavlink"]["profiles"] == ["vehicle"] and svc["camera"]["profiles"] == ["vehicle"]
    assert "profiles" not in svc["router"] and "profiles" not in svc["control"]
    assert svc["vehicle_io_mavlink"]["environment"]["SKYSERVO__vehicle_io__backend"] == "mavlink"
    assert "COMPOSE_PROFILES=sim" in (ROOT / ".env").read_text()


def test_compose_settings_load():
    from common import config
    cfg = config.load(str(ROOT / "deploy" / "compose" / "skyservo.yaml"), env={})
    assert cfg["zenoh"]["router"] == "tcp/router:7447" and cfg["timing"]["mode"] == "lockstep"


def test_router_takes_its_config_file(tmp_path):
    import json

    from common.bus import router_config
    c = router_config(None, str(ROOT / "deploy" / "zenoh" / "router.json5"))
    assert json.loads(c.get_json("listen/endpoints")) == ["tcp/0.0.0.0:7447"]
    assert json.loads(c.get_json("mode")) == "router"
    c = router_config("tcp/127.0.0.1:1234", str(ROOT / "deploy" / "zenoh" / "router.json5"))
    assert json.loads(c.get_json("listen/endpoints")) == ["tcp/127.0.0.1:1234"]
    assert json.loads(router_config(None).get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]
