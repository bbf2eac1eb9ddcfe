"""Errors a person can read: every user error of the `skyservo` CLI is one line on stderr naming the
file, option or setting, exit 2 for usage errors and 1 at run time, within seconds, no traceback.
Also: YAML 1.2 numbers, the scene loader's magnitude limits, help text and defaults, goto's ack."""
from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
import yaml

from common import config
from deploy.stack.launcher import Stack, free_port
from sim_bridge.scene import SceneError, load_scene
from tests.helpers import stack_config

ROOT = Path(__file__).resolve().parents[2]
SCENES = ROOT / "scenes"
LIMIT_S = 15.0  # generous: each of these answers in about a second (goto without a router: its 2 s timeout)


def cli(*args: str, env: dict | None = None, timeout: float = 60.0) -> tuple[subprocess.CompletedProcess, float]:
    """`python -m deploy.cli ARGS` from the repo root, with no SKYSERVO_* / ZENOH_CONFIG from the caller."""
    base = {k: v for k, v in os.environ.items() if not k.startswith("SKYSERVO") and k != "ZENOH_CONFIG"}
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "deploy.cli", *args], cwd=ROOT, capture_output=True, text=True,
                       timeout=timeout, env={**base, "COLUMNS": "200", **(env or {})})
    return r, time.monotonic() - t0


def cli_all(cases: dict) -> dict:
    """{id: (args, env)} -> {id: cli(...)}, every process at once (each is ~1 s of interpreter start-up)."""
    with ThreadPoolExecutor(max_workers=8) as pool:
        futures = {k: pool.submit(cli, *args, env=env) for k, (args, env) in cases.items()}
        return {k: f.result() for k, f in futures.items()}


def one_line(r: subprocess.CompletedProcess, took: float, code: int, *words: str) -> str:
    assert "Traceback" not in r.stderr, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert r.returncode == code, (r.returncode, r.stderr)
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert took < LIMIT_S, took
    return lines[0]


def scene_dict() -> dict:
    return yaml.safe_load((SCENES / "default.yaml").read_text())


def write_scene(path: Path, **changes) -> Path:
    d = scene_dict()
    for dotted, value in changes.items():
        node = d
        *parents, leaf = dotted.split("__")
        for p in parents:
            node = node[p]
        node[leaf] = value
    path.write_text(yaml.safe_dump(d))
    return path


# ---------------------------------------------------------------- config and scene errors: exit 2

@pytest.fixture(scope="module")
def bad_files(tmp_path_factory) -> dict:
    d = tmp_path_factory.mktemp("bad")
    (d / "broken.yaml").write_text("camera: {width: 3\n")
    (d / "list.yaml").write_text("- 1\n- 2\n")
    return {"broken": str(d / "broken.yaml"), "list": str(d / "list.yaml"), "missing": str(d / "missing.yaml")}


USAGE_CASES = {
    "scene": (["demo", "--scene", "BAD"], {}, ["demo", "BAD", "cannot read scene file"]),
    "unknown-key": (["demo", "--set", "foo.bar=1"], {}, ["--set foo.bar=1", "unknown setting 'foo'"]),
    "policy-key": (["demo", "--set", "control.policy.bogus=1"], {}, ["--set control.policy.bogus=1",
                                                                    "unknown setting 'control.policy.bogus'"]),
    "range": (["demo", "--set", "vehicle_io.watchdog_s=-1"], {}, ["vehicle_io.watchdog_s", "a number > 0", "-1"]),
    "speed": (["demo", "--speed", "100"], {}, ["--speed", "airframe.top_speed 18 m/s"]),
    "no-equals": (["demo", "--set", "nodot"], {}, ["--set nodot", "SECTION.KEY=VALUE"]),
    "wrong-type": (["demo", "--set", "vehicle_io.watchdog_s=fast"], {}, ["vehicle_io.watchdog_s", "a number"]),
    "bad-yaml-value": (["demo", "--set", "camera.width=[1"], {}, ["--set camera.width=[1", "not a YAML value"]),
    "env-timing": (["goto", "--lat", "1", "--lon", "1", "--alt", "500"], {"SKYSERVO_TIMING": "fast"},
                   ["SKYSERVO_TIMING", "timing.mode", "one of 'lockstep', 'realtime'", "'fast'"]),
    "env-key": (["goto", "--lat", "1", "--lon", "1", "--alt", "500"], {"SKYSERVO__CAMERA__WIDHT": "3"},
                ["SKYSERVO__CAMERA__WIDHT", "camera.widht"]),
    "bool": (["stack", "--set", "sim.autostart=yes"], {}, ["sim.autostart", "true or false"]),
    # goto: bad values are refused before any connection is tried (the router is a free port, nobody there)
    "goto-lat-nan": (["goto", "--lat", "nan", "--lon", "8.5", "--alt", "420"], {}, ["--lat", "finite"]),
    "goto-lon-inf": (["goto", "--lat", "47.3", "--lon", "inf", "--alt", "420"], {}, ["--lon", "finite"]),
    "goto-radius": (["goto", "--lat", "47.3", "--lon", "8.5", "--alt", "420", "--radius", "-3"], {},
                    ["--radius", "radius -3.0 m"]),
    "goto-lat-lon": (["goto", "--lat", "123", "--lon", "999", "--alt", "420"], {}, ["--lat", "latitude 123.0"]),
    "goto-alt": (["goto", "--lat", "47.3", "--lon", "8.5", "--alt", "1e6"], {}, ["--alt", "altitude"]),
    "goto-missing": (["goto", "--lat", "47.3", "--lon", "8.5"], {}, ["--alt", "required", "--help"]),
    "no-command": (["nosuchcommand"], {}, ["nosuchcommand"]),
    "scenes-cell": (["scenes", "check", "--cell", "0", str(SCENES / "default.yaml")], {}, ["--cell"]),
    "bench-methods": (["bench", "--scenes", str(SCENES / "default.yaml"), "--methods", "fsvs,nope"], {},
                      ["--methods", "nope"]),
    "demo-timeout": (["demo", "--timeout", "nan"], {}, ["--timeout"]),
    "router-listen": (["router", "--listen", "garbage"], {}, ["--listen garbage", "PROTOCOL/ADDRESS"]),
}


@pytest.fixture(scope="module")
def usage_runs() -> dict:
    nobody = f"tcp/127.0.0.1:{free_port()}"
    return cli_all({k: (args + (["--router", nobody] if args[0] == "goto" and "SKYSERVO" not in str(env) else []),
                        env) for k, (args, env, _) in USAGE_CASES.items()})


@pytest.mark.parametrize("case", list(USAGE_CASES))
def test_usage_errors_are_one_line_exit_2(usage_runs, case):
    r, took = usage_runs[case]
    line = one_line(r, took, 2, *USAGE_CASES[case][2])
    assert "goal sent" not in line and "no Zenoh router" not in line and r.stdout == ""


FILE_CASES = {"missing": ["cannot read it", "No such file"], "broken": ["not valid YAML", "line 2"],
              "list": ["top level must be a mapping"]}


def test_config_file_errors_name_the_file(bad_files):
    cases = {}
    for which in FILE_CASES:
        cases[which, "--config"] = (["demo", "--config", bad_files[which]], {})
        # the same file named by the environment says so
        cases[which, "env"] = (["goto", "--lat", "1", "--lon", "1", "--alt", "500"],
                               {"SKYSERVO_CONFIG": bad_files[which]})
    runs = cli_all(cases)
    for which, words in FILE_CASES.items():
        path = bad_files[which]
        one_line(*runs[which, "--config"], 2, f"config file {path}", *words)
        one_line(*runs[which, "env"], 2, f"config file {path} (SKYSERVO_CONFIG)", *words)


def test_config_load_raises_config_error_with_source(tmp_path):
    with pytest.raises(config.ConfigError, match=r"^config file .*nope.yaml: cannot read it"):
        config.load(str(tmp_path / "nope.yaml"), env={})
    with pytest.raises(config.ConfigError,
                       match=r"^environment SKYSERVO_TIMING: timing.mode expects one of 'lockstep', 'realtime', got"):
        config.load(env={"SKYSERVO_TIMING": "fast"})
    with pytest.raises(config.ConfigError, match="is a single setting, not a section"):
        config.load(None, ["zenoh.router.port=1"], env={})
    with pytest.raises(config.ConfigError, match="expects a finite number"):
        config.load(None, ["timing.frame_period_s=.nan"], env={})
    cfg = config.load(None, ["vehicle_io.watchdog_s=1e-1", "vehicle=007", "sim.truth=false", "camera.width=160.0"],
                      env={})
    assert cfg["vehicle_io"]["watchdog_s"] == 0.1 and cfg["vehicle"] == "007" and cfg["sim"]["truth"] is False
    assert cfg["camera"]["width"] == 160 and isinstance(cfg["camera"]["width"], int)


# ---------------------------------------------------------------- YAML 1.2 numbers

def test_yaml_12_scalars():
    got = config.yaml_load("a: 1e1\nb: 1E-3\nc: .5\nd: -2.5e+2\ne: 010\nf: 0x1F\ng: 0o17\nh: yes\ni: off\n"
                           "j: 2001-12-14\nk: .inf\nl: true\nm: ~\nn: '1e1'\no: 12\n")
    assert got == {"a": 10.0, "b": 0.001, "c": 0.5, "d": -250.0, "e": 10, "f": 31, "g": 15, "h": "yes", "i": "off",
                   "j": "2001-12-14", "k": float("inf"), "l": True, "m": None, "n": "1e1", "o": 12}
    assert isinstance(got["a"], float) and isinstance(got["o"], int)


def test_scene_numbers_follow_yaml_12(tmp_path):
    text = (SCENES / "default.yaml").read_text()
    d = scene_dict()
    text = text.replace(f"time_limit_s: {d['time_limit_s']}", "time_limit_s: 1e2")
    assert "time_limit_s: 1e2" in text
    f = tmp_path / "e.yaml"
    f.write_text(text)
    assert load_scene(f).time_limit_s == 100.0
    f.write_text(yaml.safe_dump({"name": "n", "start": {"position": [0, 0, 10]},
                                 "goal": {"position": [50, 0, 10], "radius": 1}}).replace("radius: 1", "radius: 5E-1"))
    assert load_scene(f).goal.radius == 0.5


# ---------------------------------------------------------------- scene magnitude limits

@pytest.mark.parametrize("changes, field", [
    ({"goal__position": [1e12, 0.0, 10.0]}, "goal.position"),
    ({"goal__position": [9000.0, 0.0, 10.0], "start__position": [-9000.0, 0.0, 10.0]}, "goal.position"),
    ({"time_limit_s": 86401}, "time_limit_s"),
    ({"start__yaw_deg": float("nan")}, "start.yaw_deg"),
    ({"start__yaw_deg": 1e9}, "start.yaw_deg"),
    ({"buildings": [{"center": [0.0, 1e7], "size": [10.0, 10.0, 10.0]}]}, "buildings[0].center"),
    ({"buildings": [{"center": [0.0, 100.0], "size": [10.0, 1e6, 10.0]}]}, "buildings[0].size"),
    ({"goal__radius": 5000.0}, "goal"),
    ({"origin": {"lat": 89.9}}, "origin.lat"),
], ids=["goal-1e12", "goal-18km", "day", "yaw-nan", "yaw-huge", "center", "size", "radius", "pole"])
def test_absurd_magnitudes_are_refused_with_the_field(tmp_path, changes, field):
    f = write_scene(tmp_path / "s.yaml", **changes)
    with pytest.raises(SceneError) as e:
        load_scene(f)
    assert e.value.source == str(f) and e.value.detail.startswith(field), str(e.value)
    assert str(e.value) == f"{f}: {e.value.detail}"


def test_scenes_check_far_goal_is_one_line_per_file_without_the_path_twice(tmp_path):
    far = write_scene(tmp_path / "far.yaml", goal__position=[1e12, 0.0, 10.0])
    r, took = cli("scenes", "check", str(far))
    assert r.returncode == 1 and took < LIMIT_S and "Traceback" not in r.stderr, r.stderr
    line = next(ln for ln in r.stdout.splitlines() if ln.startswith("FAIL"))
    assert line.count(str(far)) == 1 and "goal.position" in line, line


# ---------------------------------------------------------------- goto

def test_goto_and_engage_without_a_router_are_one_line_exit_1():
    ep = f"tcp/127.0.0.1:{free_port()}"  # nothing listens there
    runs = cli_all({"goto": (["goto", "--lat", "47.3", "--lon", "8.5", "--alt", "420", "--router", ep], {}),
                    "engage": (["engage", "--router", ep], {})})
    for r, took in runs.values():
        one_line(r, took, 1, "no Zenoh router at", ep, "waited 2000 ms")
        assert took < 8.0 and r.stdout == ""  # the 2 s connect timeout, not zenoh's 10 s


def test_goto_acknowledged_by_control_and_nobody_answering(tmp_path):
    cfg = stack_config("lockstep")
    goal = ["--lat", "47.3771", "--lon", "8.5420", "--alt", "418"]
    with Stack(cfg, SCENES / "default.yaml", tmp_path / "c", services=("control",)) as stack:
        r, took = cli("goto", *goal, "--router", stack.endpoint, "--vehicle-id", cfg["vehicle"])
        assert r.returncode == 0, r.stderr
        assert "goal accepted by control" in r.stdout and r.stderr == "" and took < LIMIT_S
        assert stack.stats()["control"]["counters"]["goal.accepted"] >= 1
        # the same router, a vehicle nobody runs
        r, took = cli("goto", *goal, "--router", stack.endpoint, "--vehicle-id", "nobody", "--timeout", "1")
        one_line(r, took, 1, "no control answered on", stack.endpoint, "vehicle nobody")
        assert r.stdout == ""


def test_goto_hold_gives_a_restarted_control_its_goal(tmp_path):
    import signal
    cfg = stack_config("lockstep")
    goal = ["--lat", "47.3771", "--lon", "8.5420", "--alt", "418"]
    with Stack(cfg, SCENES / "default.yaml", tmp_path / "c", services=("control",)) as stack:
        p = subprocess.Popen([sys.executable, "-m", "deploy.cli", "goto", *goal, "--hold", "--router",
                              stack.endpoint, "--vehicle-id", cfg["vehicle"]], cwd=ROOT, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
        try:
            assert "goal accepted by control" in p.stdout.readline()
            assert "holding" in p.stdout.readline()
            stack.kill("control")  # the supervisor starts a fresh control, which has heard no goal
            deadline = time.monotonic() + 30.0
            while time.monotonic() < deadline:
                if stack.supervision()["restarts"].get("control") and \
                        stack.stats(0.5).get("control", {}).get("counters", {}).get("goal.accepted", 0) >= 1:
                    break
                time.sleep(0.2)
            else:
                raise AssertionError(f"the restarted control has no goal: {stack.stats()}")
            p.send_signal(signal.SIGINT)
            assert p.wait(timeout=10) == 0
        finally:
            p.kill()


# ---------------------------------------------------------------- start-up failures of other commands

def test_start_up_failures_are_one_line_exit_1(tmp_path):
    """A router on a taken port, a stack whose router cannot bind, a demo whose perception cannot
    start (no such model): one line that says which part and why, exit 1, every child stopped."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        ep = f"tcp/127.0.0.1:{s.getsockname()[1]}"
        runs = cli_all({"router": (["router", "--listen", ep], {}),
                        "stack": (["stack", "--port", ep.rsplit(":", 1)[1], "--out", str(tmp_path / "st")], {}),
                        "demo": (["demo", "--out", str(tmp_path / "d"), "--set",
                                  f"perception.model_path={tmp_path / 'nope.pt'}"], {})})
    one_line(*runs["router"], 1, ep, "Address already in use")
    one_line(*runs["stack"], 1, "did not come up", ep)
    one_line(*runs["demo"], 1, "stack did not come up", "perception", "nope")


# ---------------------------------------------------------------- help text and defaults

def _walk(parser: argparse.ArgumentParser, name: str = "skyservo"):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub_name, sub in action.choices.items():
                yield from _walk(sub, f"{name} {sub_name}")
        else:
            yield name, parser, action


def test_every_option_has_help_and_shows_its_default():
    from deploy.cli.skyservo import build_parser
    seen = set()
    for name, parser, action in _walk(build_parser()):
        if isinstance(action, argparse._HelpAction):
            continue
        seen.add(name)
        opt = "/".join(action.option_strings) or action.dest
        assert action.help, f"{name} {opt}: no help text"
        text = parser._get_formatter()._expand_help(action)
        if action.option_strings and action.default not in (None, False, [], argparse.SUPPRESS):
            assert "default" in text, f"{name} {opt}: default {action.default!r} not shown in {text!r}"
        if action.required and action.option_strings:
            assert "required" in text, f"{name} {opt}"
    for cmd in ("skyservo router", "skyservo goto", "skyservo demo", "skyservo scenes check",
                "skyservo saliency train"):
        assert cmd in seen
    r, _ = cli("goto", "--help")
    assert r.returncode == 0
    for piece in ("--lat", "--lon", "--radius", "(default: 3.0)", "--timeout", "(default: 5.0)", "(required)"):
        assert piece in r.stdout, piece
    r, _ = cli("router", "--help")
    assert "(default: the --config file's, else tcp/127.0.0.1:7447)" in r.stdout


def test_stack_config_yaml_loads_back_and_records_the_router(tmp_path):
    """The out folder's config.yaml is what every child reads: it loads back through the stricter
    loader (types, YAML 1.2) and names the router the stack really used."""
    cfg = stack_config("lockstep")
    with Stack(cfg, SCENES / "default.yaml", tmp_path / "s", services=()) as stack:
        endpoint = stack.endpoint
    again = config.load(str(tmp_path / "s" / "config.yaml"), env={})
    assert again["vehicle"] == cfg["vehicle"]
    assert again["zenoh"]["router"] == endpoint
