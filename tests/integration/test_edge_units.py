"""The edge companion install (deploy/edge/): its systemd units fly head_on against the simulated PX4.

Each unit file is parsed, and its own ExecStart, Environment= and EnvironmentFile= (with systemd's
${VAR} expansion) start the process; only the install paths are mapped to this checkout
(/opt/skyservo/bin/python -> this Python, /etc/skyservo/* -> a copy of the edge config in a
temp folder, WorkingDirectory -> an empty temp folder, so no relative path is relied on). The
vehicle is `skyservo sim --router EP --mavlink udpout:...`: the simulator as a PX4 autopilot,
its camera on Zenoh. The sim's camera is the camera here, so the camera unit runs beside the
flight on another vehicle id, replaying a generated video through the same ExecStart; its frames
are counted. The operator's part is the CLI: `skyservo goto --hold`, `skyservo engage`. Judged
from the sim's result.json; the CPU and RSS of every edge process during the flight are printed.
"""
from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
import yaml
import zenoh

from common import config, keys
from common.bus import wait_for_tokens
from common.geometry import enu_to_geodetic
from common.messages import DecodeError, VehicleStatus, decode
from deploy.security.secrets import init
from deploy.stack.launcher import Operator, free_port
from sim_bridge.scene import load_scene

ROOT = Path(__file__).resolve().parents[2]
EDGE = ROOT / "deploy" / "edge"
UNITS = {"router": "skyservo-router.service", "perception": "skyservo-perception.service",
         "control": "skyservo-control.service", "vehicle_io": "skyservo-vehicle-io.service",
         "camera": "skyservo-camera.service"}
SCENE = ROOT / "scenes" / "head_on.yaml"


# ------------------------------------------------------------------ reading the deploy files

def parse_unit(path: Path) -> dict[str, list[tuple[str, str]]]:
    """A systemd unit file as {section: [(key, value), ...]}; keys may repeat (Environment=)."""
    out: dict[str, list[tuple[str, str]]] = {}
    section = None
    for raw in path.read_text().splitlines():
        line = raw.strip()
        if not line or line[0] in "#;":
            continue
        if line.startswith("[") and line.endswith("]"):
            section = line[1:-1]
            out.setdefault(section, [])
            continue
        assert section is not None and "=" in line, f"{path.name}: not a unit line: {raw!r}"
        k, v = line.split("=", 1)
        out[section].append((k.strip(), v.strip()))
    return out


def values(unit: dict, section: str, key: str) -> list[str]:
    return [v for k, v in unit.get(section, []) if k == key]


def one(unit: dict, section: str, key: str) -> str:
    vs = values(unit, section, key)
    assert len(vs) == 1, f"{key}= in [{section}]: {vs}"
    return vs[0]


def parse_env_file(path: Path) -> dict[str, str]:
    env = {}
    for raw in path.read_text().splitlines():
        line = raw.strip()
        if not line or line[0] in "#;":
            continue
        assert "=" in line and not line.startswith("export "), f"{path.name}: not KEY=VALUE: {raw!r}"
        k, v = line.split("=", 1)
        v = v.strip()
        if len(v) >= 2 and v[0] == v[-1] and v[0] in "'\"":
            v = v[1:-1]
        env[k.strip()] = v
    return env


def expand(execstart: str, env: dict[str, str]) -> list[str]:
    """systemd's ExecStart: words as a shell splits them; ${VAR} stays one word, a word that is
    exactly $VAR splits on whitespace."""
    argv = []
    for word in shlex.split(execstart):
        m = re.fullmatch(r"\$([A-Za-z_][A-Za-z0-9_]*)", word)
        if m:
            argv += env.get(m.group(1), "").split()
            continue
        argv.append(re.sub(r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}", lambda g: env.get(g.group(1), ""), word))
    return argv


# ------------------------------------------------------------------ CPU and memory of a process

CLK_TCK = os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> float:
    """utime + stime of a process [s] (/proc/PID/stat, fields 14 and 15)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def rss_mb(pid: int) -> tuple[float, float, int]:
    """(VmRSS, RssShmem [MB], threads): Zenoh's shared-memory pools count in every receiver's RSS."""
    kb = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(("VmRSS:", "RssShmem:", "Threads:")):
            kb[line.split(":")[0]] = int(line.split()[1])
    return kb.get("VmRSS", 0) / 1024, kb.get("RssShmem", 0) / 1024, kb.get("Threads", 0)


# ------------------------------------------------------------------ the static checks

def test_units_restart_on_failure_as_skyservo_under_the_target_with_one_config():
    target = parse_unit(EDGE / "skyservo.target")
    wanted = " ".join(values(target, "Unit", "Wants")).split()
    assert sorted(wanted) == sorted(UNITS.values())
    env_file = parse_env_file(EDGE / "skyservo.env")
    for name, fname in UNITS.items():
        u = parse_unit(EDGE / fname)
        assert one(u, "Unit", "PartOf") == "skyservo.target", fname
        assert one(u, "Install", "WantedBy") == "skyservo.target", fname
        assert (one(u, "Unit", "StartLimitBurst"), one(u, "Unit", "StartLimitIntervalSec")) == ("5", "120"), fname
        assert one(u, "Service", "Restart") == "on-failure", fname
        assert float(one(u, "Service", "RestartSec")) > 0, fname
        assert one(u, "Service", "User") == "skyservo", fname
        assert one(u, "Service", "StandardOutput") == one(u, "Service", "StandardError") == "journal", fname
        assert one(u, "Service", "EnvironmentFile") == "/etc/skyservo/skyservo.env", fname
        assert "SKYSERVO_CONFIG=/etc/skyservo/skyservo.yaml" in values(u, "Service", "Environment"), fname
        assert one(u, "Service", "ExecStart").startswith("/opt/skyservo/bin/python -m "), fname
        if name != "router":
            assert "skyservo-router.service" in one(u, "Unit", "After"), fname
        for var in re.findall(r"\$\{?([A-Za-z_][A-Za-z0-9_]*)", one(u, "Service", "ExecStart")):
            assert var in env_file, f"{fname}: ExecStart uses ${var}, which skyservo.env does not set"
        if name != "router":  # each its own identity; the router its generated, secure config
            assert f"ZENOH_CONFIG=/etc/skyservo/secrets/{name}.json5" in values(u, "Service", "Environment"), fname
        else:
            assert one(u, "Service", "ExecStart").endswith("--config /etc/skyservo/secrets/router.json5")
    assert env_file["SKYSERVO_TIMING"] == "realtime"
    assert not {"SKYSERVO_ROUTER", "ZENOH_CONFIG"} & set(env_file), "the secrets' endpoint must not be overridden"
    cfg = config.load(str(EDGE / "skyservo.yaml"), env={})  # every key known, every type right
    assert cfg["timing"]["mode"] == "realtime" and cfg["vehicle_io"]["backend"] == "mavlink"
    assert cfg["perception"]["mask_backend"] == "learned" and cfg["perception"]["inference"] == "onnx"
    sched = cfg["scheduling"]  # what systemd sets is what the process checks: one without the other refuses
    assert sched["policy"] != "other"
    for name, fname in UNITS.items():
        u = parse_unit(EDGE / fname)
        assert name in sched["roles"], fname
        assert (one(u, "Service", "Nice"), one(u, "Service", "CPUSchedulingPolicy"),
                one(u, "Service", "CPUSchedulingPriority")) == (str(sched["nice"]), sched["policy"],
                                                                str(sched["rt_priority"])), fname
    assert not values(parse_unit(EDGE / "skyservo-recorder.service"), "Service", "CPUSchedulingPolicy")


def test_the_recorder_unit_reads_as_the_recorder_role_and_install_adds_it_only_with_record(tmp_path):
    u = parse_unit(EDGE / "skyservo-recorder.service")
    assert one(u, "Unit", "PartOf") == one(u, "Install", "WantedBy") == "skyservo.target"
    assert "ZENOH_CONFIG=/etc/skyservo/secrets/recorder.json5" in values(u, "Service", "Environment")
    assert one(u, "Service", "ExecStart").startswith("/opt/skyservo/bin/python -m deploy.cli record --out ")
    assert one(u, "Service", "SuccessExitStatus") == "143" and one(u, "Service", "User") == "skyservo"
    argv = ["bash", str(EDGE / "install.sh"), "--dry-run", "--prefix", str(tmp_path / "opt"), "--etc",
            str(tmp_path / "etc"), "--unit-dir", str(tmp_path / "u"), "--python", sys.executable]
    plain, rec = (subprocess.run(argv + extra, capture_output=True, text=True, timeout=60)
                  for extra in ([], ["--record"]))
    assert plain.returncode == rec.returncode == 0, plain.stderr + rec.stderr
    assert "skyservo-recorder.service" not in plain.stdout and "secrets,recording" not in plain.stdout  # the extra
    assert f"{tmp_path / 'u'}/skyservo-recorder.service" in rec.stdout and "secrets,recording" in rec.stdout
    enable = next(ln for ln in rec.stdout.splitlines() if "systemctl enable" in ln)
    assert enable.endswith("skyservo-recorder.service")


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="no systemd-analyze here")
def test_systemd_analyze_verifies_the_units(tmp_path):
    for fname in [*UNITS.values(), "skyservo.target", "skyservo-recorder.service"]:
        text = (EDGE / fname).read_text().replace("/opt/skyservo/bin/python", sys.executable)
        (tmp_path / fname).write_text(text)
    r = subprocess.run(["systemd-analyze", "verify", "--man=no", *sorted(str(p) for p in tmp_path.iterdir())],
                       capture_output=True, text=True, timeout=60)
    problems = [ln for ln in (r.stdout + r.stderr).splitlines() if "skyservo" in ln]
    assert r.returncode == 0 and not problems, r.stdout + r.stderr


def test_install_script_parses_and_its_dry_run_prints_every_step_and_changes_nothing(tmp_path):
    script = EDGE / "install.sh"
    assert subprocess.run(["bash", "-n", str(script)]).returncode == 0
    assert script.read_text().splitlines()[:35].count("set -euo pipefail") == 1
    prefix, etc, units = tmp_path / "opt", tmp_path / "etc", tmp_path / "units"
    r = subprocess.run(["bash", str(script), "--dry-run", "--prefix", str(prefix), "--etc", str(etc),
                        "--unit-dir", str(units), "--python", sys.executable],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    out = r.stdout
    assert "useradd --system" in out or "user skyservo exists" in out
    assert f"{sys.executable} -m venv {prefix}" in out or f"venv {prefix} exists" in out
    pip = re.search(r"pip install .*" + re.escape(str(ROOT)) + r"\\?\[([a-z,\\]+?)\\?\]", out)
    extras = pip.group(1).replace("\\", "").split(",") if pip else []  # printf %q writes \[perception\,camera\]
    assert "perception" in extras and "sim" not in extras and "tools" not in extras, out
    for fname in [*UNITS.values(), "skyservo.target"]:
        assert f"{units}/{fname}" in out
    assert f"{etc}/skyservo.yaml" in out and f"{etc}/skyservo.env" in out
    assert f"skyservo secrets init {etc}/secrets --endpoint tls/127.0.0.1:7447" in out and "secrets" in extras
    assert f"chown root:root {etc}/secrets/ca.key" in out
    assert "systemctl daemon-reload" in out and "systemctl enable skyservo.target" in out
    assert not prefix.exists() and not etc.exists() and not units.exists(), "a dry run changed files"
    bad = subprocess.run(["bash", str(script), "--bogus"], capture_output=True, text=True)
    assert bad.returncode == 2 and "unknown option" in bad.stderr


# ------------------------------------------------------------------ the flight

def _video(path: Path, seconds: float = 300.0, fps: int = 10) -> Path:
    """A replayable video for the camera unit: a textured image drifting sideways. It outlasts the
    flight (150 s after the engage, and the set-up before): the unit stops at its end, and a stopped
    unit fails the test (the rigid airframe's flight outlasted 120 s in CI on 2026-12-21)."""
    import cv2
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (320, 240))
    assert w.isOpened(), "OpenCV cannot write MJPG here"
    base = cv2.resize(np.random.default_rng(0).integers(0, 255, (60, 120, 3), dtype=np.uint8), (640, 240),
                      interpolation=cv2.INTER_CUBIC)
    for i in range(int(seconds * fps)):
        w.write(np.ascontiguousarray(np.roll(base, -2 * i, axis=1)[:, :320]))
    w.release()
    return path


class Edge:
    """The edge set started from its unit files, with paths mapped into a temp folder."""

    def __init__(self, tmp: Path, port: int, udp: int, vehicle: str):
        self.tmp = tmp
        self.endpoint = f"tls/127.0.0.1:{port}"
        self.vehicle = vehicle
        (tmp / "logs").mkdir()
        (tmp / "state").mkdir()
        # what install.sh makes on the vehicle, on this flight's port; the camera unit flies its own vehicle id
        self.secrets = tmp / "secrets"
        init(self.secrets, endpoint=self.endpoint, vehicles=[vehicle, vehicle + "cam"])
        self.paths = {"/opt/skyservo/bin/python": sys.executable,
                      "/etc/skyservo/secrets": str(self.secrets),
                      "/etc/skyservo/skyservo.yaml": str(tmp / "skyservo.yaml"),
                      "/etc/skyservo/skyservo.env": str(tmp / "skyservo.env"),
                      "/etc/skyservo/camera.yaml": str(ROOT / "services/vehicle_io/calibration/sim_320x240.yaml"),
                      "/opt/skyservo/share/skyservo": str(ROOT),
                      "/var/lib/skyservo": str(tmp / "state")}
        cfg = yaml.safe_load((EDGE / "skyservo.yaml").read_text())
        cfg["vehicle"] = vehicle
        cfg["vehicle_io"]["mavlink"]["url"] = f"udpin:127.0.0.1:{udp}"  # the sim sends to it (udpout)
        (tmp / "skyservo.yaml").write_text(self.map(yaml.safe_dump(cfg, sort_keys=False)))
        env = (EDGE / "skyservo.env").read_text()
        env = re.sub(r"(?m)^SKYSERVO_CAMERA_SOURCE=.*$", f"SKYSERVO_CAMERA_SOURCE={_video(tmp / 'camera.avi')}", env)
        (tmp / "skyservo.env").write_text(self.map(env))
        self.cfg_path = tmp / "skyservo.yaml"
        self.procs: dict[str, subprocess.Popen] = {}
        self.nice: dict[str, int | None] = {}
        self._logs = []

    def map(self, text: str) -> str:
        for a, b in sorted(self.paths.items(), key=lambda kv: -len(kv[0])):
            text = text.replace(a, b)
        return text

    def command(self, name: str) -> tuple[list[str], dict[str, str], str]:
        """argv, environment and working directory of one unit, as systemd would give them."""
        u = parse_unit(EDGE / UNITS[name])
        env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "LANG": "C.UTF-8", "HOME": str(self.tmp / "state"),
               "USER": "skyservo", "LOGNAME": "skyservo"}
        for line in values(u, "Service", "Environment"):  # Environment= first, EnvironmentFile= wins
            env.update(dict(kv.split("=", 1) for kv in shlex.split(self.map(line))))
        for f in values(u, "Service", "EnvironmentFile"):
            path = Path(self.map(f.lstrip("-")))
            assert path.is_file() or f.startswith("-"), f"{UNITS[name]}: EnvironmentFile {path} missing"
            if path.is_file():
                env.update({k: self.map(v) for k, v in parse_env_file(path).items()})
        # the units run the installed package; here it is this checkout (cwd is not the repository)
        env["PYTHONPATH"] = str(ROOT)
        argv = [self.map(a) for a in expand(one(u, "Service", "ExecStart"), env)]
        cwd = self.map(one(u, "Service", "WorkingDirectory"))
        return argv, env, cwd

    def start(self, name: str, extra_env: dict | None = None) -> subprocess.Popen:
        argv, env, cwd = self.command(name)
        if os.geteuid() != 0:  # systemd sets the unit's priority before exec; here only root can, and the
            env.update(SKYSERVO__scheduling__nice="0", SKYSERVO__scheduling__policy="other")  # process would refuse
        env.update(extra_env or {})
        log = open(self.tmp / "logs" / f"{name}.log", "w")
        self._logs.append(log)
        p = self.procs[name] = subprocess.Popen(argv, env=env, cwd=cwd, stdout=log, stderr=subprocess.STDOUT)
        nice = values(parse_unit(EDGE / UNITS[name]), "Service", "Nice")
        if nice:  # as systemd does (as root); set before the interpreter starts its threads, which inherit it
            try:
                os.setpriority(os.PRIO_PROCESS, p.pid, int(nice[-1]))
                self.nice[name] = int(nice[-1])
            except PermissionError:
                self.nice[name] = None  # not root: the unit's Nice= is not applied here
        return p

    def log(self, name: str, lines: int = 15) -> str:
        text = (self.tmp / "logs" / f"{name}.log").read_text(errors="replace").splitlines()
        return "\n".join(text[-lines:])

    def check_alive(self) -> None:
        for n, p in self.procs.items():
            if p.poll() is not None:
                pytest.fail(f"{n} exited ({p.returncode}):\n{self.log(n)}")

    def stop(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)  # what systemctl stop sends
        deadline = time.monotonic() + 10.0
        for p in self.procs.values():
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for f in self._logs:
            f.close()


def _wait_for(pred, timeout_s: float, what: str, edge: Edge, step: float = 0.1):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        edge.check_alive()
        time.sleep(step)
    pytest.fail(f"timed out after {timeout_s:.0f} s waiting for {what}")


def test_edge_units_fly_head_on_to_the_goal_against_the_simulated_px4(tmp_path):
    t_start = time.monotonic()
    vehicle = "e" + uuid.uuid4().hex[:8]
    edge = Edge(tmp_path, free_port(), free_port(socket.SOCK_DGRAM), vehicle)
    cfg = config.load(str(edge.cfg_path), env={})
    udp = cfg["vehicle_io"]["mavlink"]["url"].rsplit(":", 1)[1]
    scene = load_scene(SCENE)
    lat, lon, alt = enu_to_geodetic(scene.goal.position, scene.origin.lat, scene.origin.lon, scene.origin.alt)
    operator_env = {k: v for k, v in os.environ.items() if not k.startswith(("SKYSERVO", "ZENOH"))}
    operator_env.update(SKYSERVO_CONFIG=str(edge.cfg_path), PYTHONPATH=str(ROOT),
                        ZENOH_CONFIG=str(edge.secrets / "operator.json5"))  # goto, engage: the operator
    cfg["zenoh"] = dict(cfg["zenoh"], config_file=str(edge.secrets / "operator.json5"), router=edge.endpoint)
    helpers: dict[str, subprocess.Popen] = {}
    op = None
    samples: dict[str, list] = {}
    try:
        edge.start("router")
        _wait_for(lambda: "listening on" in edge.log("router"), 20, "the router's 'listening on'", edge)
        key = str(edge.secrets / "mavlink.key")  # MAVLink 2 signing between vehicle_io and the (sim's) PX4
        for name in ("perception", "control", "vehicle_io"):
            edge.start(name, {"SKYSERVO__vehicle_io__mavlink__signing_key_file": key} if name == "vehicle_io" else {})
        # the sim's camera is this flight's camera: the camera unit replays a video on a vehicle of its own
        edge.start("camera", {"SKYSERVO_VEHICLE": vehicle + "cam"})
        op = Operator(cfg, services=()).open()
        session = op.session
        frames = {"camera": 0}
        cam_sub = session.declare_subscriber(keys.key(vehicle + "cam", "image"),
                                             lambda s: frames.__setitem__("camera", frames["camera"] + 1))
        _wait_for(lambda: not wait_for_tokens(session, vehicle, ["perception", "control", "vehicle_io"], 0.5), 60,
                  "the edge services' liveliness tokens", edge)
        sim_log = open(tmp_path / "logs" / "sim.log", "w")
        edge._logs.append(sim_log)
        helpers["sim"] = subprocess.Popen(
            [sys.executable, "-m", "deploy.cli", "sim", "--config", str(edge.cfg_path), "--router", edge.endpoint,
             "--mavlink", f"udpout:127.0.0.1:{udp}", "--scene", str(SCENE), "--out", str(tmp_path / "sim"),
             "--set", f"sim.mavlink_signing_key_file={key}"],
            cwd=ROOT, env=operator_env | {"ZENOH_CONFIG": str(edge.secrets / "sim_bridge.json5")}, stdout=sim_log,
            stderr=subprocess.STDOUT)
        edge.procs["sim"] = helpers["sim"]  # watched for an early exit with the others
        status_sub = session.declare_subscriber(keys.key(vehicle, "vehicle_status"), zenoh.handlers.RingChannel(4))
        op.watch_done()

        def link_ok():
            s = status_sub.handler.try_recv()
            try:
                return s is not None and decode(s.payload.to_bytes(), VehicleStatus).link == "ok"
            except DecodeError:
                return False
        _wait_for(link_ok, 60, "vehicle_io to report the MAVLink link ok (the sim's PX4 heartbeat)", edge)
        goto_log = open(tmp_path / "logs" / "goto.log", "w")
        edge._logs.append(goto_log)
        helpers["goto"] = subprocess.Popen(
            [sys.executable, "-m", "deploy.cli", "goto", "--lat", repr(lat), "--lon", repr(lon), "--alt", repr(alt),
             "--radius", str(scene.goal.radius), "--timeout", "20", "--hold"],
            cwd=ROOT, env=operator_env, stdout=goto_log, stderr=subprocess.STDOUT)
        edge.procs["goto"] = helpers["goto"]
        _wait_for(lambda: "goal accepted" in edge.log("goto"), 30, "`skyservo goto` to say the goal was accepted", edge)
        eng = subprocess.run([sys.executable, "-m", "deploy.cli", "engage", "--timeout", "30"], cwd=ROOT,
                             env=operator_env, capture_output=True, text=True, timeout=60)
        assert eng.returncode == 0 and "OFFBOARD, armed" in eng.stdout, eng.stdout + eng.stderr
        t_engaged = time.monotonic()

        # the flight: sample every edge process once a second until the sim says done
        pids = {n: p.pid for n, p in edge.procs.items() if n in UNITS}
        pids["sim (not edge)"] = helpers["sim"].pid  # without its render process
        base = {n: (time.monotonic(), cpu_s(pid)) for n, pid in pids.items()}
        samples = {n: [] for n in pids}
        next_sample = [time.monotonic() + 1.0]

        def sample():
            if time.monotonic() >= next_sample[0]:
                next_sample[0] += 1.0
                for n, pid in pids.items():
                    samples[n].append((time.monotonic(), cpu_s(pid), *rss_mb(pid)))
            edge.check_alive()
        result = op.wait_done(150, observer=sample)  # TimeoutError: no 'done' within 150 s of the engage
        flight_s = time.monotonic() - t_engaged
        stats = {n: v["counters"] for n, v in op.stats().items()}
        cam_sub.undeclare()
    finally:
        if op is not None:
            op.close()
        edge.stop()  # the units, the sim and the operator's goto --hold: SIGTERM, then SIGKILL

    on_disk = json.loads((tmp_path / "sim" / "result.json").read_text())
    assert on_disk["success"] == result["success"]
    print(f"\nedge set from deploy/edge/*.service: head_on {'goal' if result['success'] else result.get('status')}"
          f", min dist {result['min_dist_m']:.1f} m, {result['sim_time_s']:.1f} s sim; flight {flight_s:.0f} s, "
          f"test {time.monotonic() - t_start:.0f} s wall; camera unit published {frames['camera']} frames")
    print(f"{'process':<16} {'CPU % of a core':>16} {'RSS MB (max)':>13} {'of it shm MB':>13} {'threads':>8}")
    for n, rows in samples.items():
        if not rows:
            continue
        t0, c0 = base[n]
        t1, c1 = rows[-1][0], rows[-1][1]
        print(f"{n:<16} {100 * (c1 - c0) / (t1 - t0):>16.1f} {max(r[2] for r in rows):>13.1f} "
              f"{max(r[3] for r in rows):>13.1f} {max(r[4] for r in rows):>8d}")
    print(f"Nice= applied: {edge.nice}; load average at the end {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print("exit codes after SIGTERM: " + ", ".join(f"{n} {p.returncode}" for n, p in edge.procs.items()))
    assert result["success"] and not result["collided"], result
    assert result["min_dist_m"] > 1.0, result
    vio, ctl, per = stats["vehicle_io"], stats["control"], stats["perception"]
    assert "MAVLink 2 signing on" in edge.log("vehicle_io", 400)
    assert stats["sim_bridge"].get("rejected.mavlink", 0) == 0, "the PX4 dropped vehicle_io's signed messages"
    assert vio.get("engaged", 0) == 1 and vio.get("setpoints_sent", 0) > 10 * result["sim_time_s"] * 0.5
    assert ctl.get("received.gps", 0) > 0 and ctl.get("mode.avoid", 0) > 0  # GPS from vehicle_io's MAVLink
    assert per.get("frames", 0) > 5 * result["sim_time_s"], per  # 10 Hz camera, at least half of it
    assert f"learned mask from {ROOT / 'models' / 'boc_saliency.onnx'} on onnx" in edge.log("perception", 400)
    for n in UNITS:  # systemctl stop sends SIGTERM: a clean stop, not a failure to restart
        assert edge.procs[n].returncode in (0, -signal.SIGTERM), f"{n}: {edge.procs[n].returncode}\n{edge.log(n)}"
    assert frames["camera"] > 50, "the camera unit published (almost) no frames"
