"""The one launcher: router + every service as its own process, started with subprocess.

Children start with subprocess (fork + exec in C, no Python in between), so the supervisor may
restart one while the launcher's Zenoh session runs; never fork Python code after zenoh.open.
"""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import yaml
import zenoh

from common import config, keys, scheduling, topics
from common.bus import open_session, wait_for_tokens
from common.config import ConfigError
from common.geometry import enu_to_geodetic
from common.messages import DecodeError, Goal, Header, SimEvent, Stats, VehicleRequest, VehicleStatus, decode, encode
from deploy.stack.supervisor import RestartPolicy, Supervisor
from sim_bridge.episode import run_problem
from sim_bridge.scene import Scene, load_scene, scene_to_dict

SERVICES = ("sim_bridge", "perception", "control", "vehicle_io")
# restarted when they die; the simulator is the world: when it dies the episode is over
RESTARTABLE = ("router", "perception", "control", "vehicle_io")
MODULES = {"sim_bridge": "sim_bridge", "perception": "services.perception", "control": "services.control",
           "vehicle_io": "services.vehicle_io"}


def _describe(ev: dict) -> str:
    extra = ", ".join(f"{k} {v}" for k, v in ev.items() if k not in ("t_s", "event", "service"))
    return f"t={ev['t_s']:.1f} s {ev['service']} {ev['event'].replace('_', ' ')}" + (f" ({extra})" if extra else "")


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def secrets_dir(cfg: dict) -> Path | None:
    """zenoh.secrets, checked: a folder made by `skyservo secrets init` with a config for every role."""
    d = cfg["zenoh"].get("secrets")
    if not d:
        return None
    d = Path(d).resolve()
    missing = [f"{r}.json5" for r in ("router",) + topics.ROLES if not (d / f"{r}.json5").is_file()]
    if missing:
        raise ConfigError(f"zenoh.secrets {d}: no {', '.join(missing)}; make it with `skyservo secrets init {d}`")
    try:
        vehicles = json.loads((d / "manifest.json").read_text())["vehicles"]
    except (OSError, ValueError, KeyError):
        vehicles = None  # made by hand: the router's rules will tell
    if vehicles is not None and cfg["vehicle"] not in vehicles:
        raise ConfigError(f"zenoh.secrets {d}: its access control covers vehicles {', '.join(vehicles)}, not "
                          f"{cfg['vehicle']}; add it with `skyservo secrets init {d} --vehicle {cfg['vehicle']}`")
    return d


def with_vehicle(cfg: dict, vehicle: str) -> dict:
    """`sim`: vehicle_io sends setpoints to the sim over Zenoh. `mavlink`: vehicle_io's MAVLink
    backend flies the sim's PX4 endpoint over a loopback UDP link of its own; setpoints carry
    no frame number there, so the whole loop runs in real time."""
    if vehicle == "sim":
        return cfg
    if vehicle != "mavlink":
        raise ValueError(f"unknown vehicle {vehicle!r} (sim or mavlink)")
    port = free_port(socket.SOCK_DGRAM)
    cfg = dict(cfg, timing=dict(cfg["timing"], mode="realtime"),
               sim=dict(cfg["sim"], mavlink=f"udpout:127.0.0.1:{port}"))
    vio = dict(cfg["vehicle_io"], backend="mavlink")
    vio["mavlink"] = dict(vio["mavlink"], url=f"udpin:127.0.0.1:{port}", autopilot="px4")
    cfg["vehicle_io"] = vio
    return cfg


def request_vehicle(session: zenoh.Session, vehicle: str, action: str, timeout_s: float,
                    ready=lambda st: True) -> VehicleStatus:
    """Send vehicle_io an engage / release request once a status satisfies `ready`, and return the
    first status that counts the request as done (an older status could carry an older error)."""
    sub = session.declare_subscriber(keys.key(vehicle, "vehicle_status"), zenoh.handlers.FifoChannel(64))
    try:
        first = _await_status(sub, ready, timeout_s, "ready")
        before = first.counters.get(f"{action}_done", 0)
        request = VehicleRequest(header=Header(vehicle, 0, time.time_ns(), "operator"), action=action)
        session.put(keys.key(vehicle, "vehicle_request"), encode(request),
                    congestion_control=zenoh.CongestionControl.BLOCK)
        return _await_status(sub, lambda st: st.counters.get(f"{action}_done", 0) > before, timeout_s,
                             f"done with {action}")
    finally:
        sub.undeclare()


def _await_status(sub, pred, timeout_s: float, what: str) -> VehicleStatus:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        s = sub.handler.try_recv()
        if s is None:
            time.sleep(0.02)
            continue
        try:
            st = decode(s.payload.to_bytes(), VehicleStatus)
        except DecodeError:
            continue
        if pred(st):
            return st
    raise RuntimeError(f"vehicle_io: not {what} within {timeout_s:.0f} s")


class GaveUp(RuntimeError):
    """The supervisor stopped restarting a service: the flight cannot go on."""


DEFAULT_RESTART = RestartPolicy()  # read only: one instance serves every Stack


class Operator:
    """The operator's side of one vehicle's flights, over a client session on a running router: the
    goal and the episode's reset latched for services that (re)start later, the start event, the
    wait for the sim's result, stats, engage. Stack is one that also runs the router and services;
    `skyservo mission` (deploy/stack/mission.py) is one against services that run elsewhere (a compose
    stack, other hosts). `services`: those it expects, by name (begin() waits for control's
    goal only when control is one of them)."""

    def __init__(self, cfg: dict, services=SERVICES):
        self.cfg = cfg
        self.services = tuple(services)
        self.session: zenoh.Session | None = None
        self.sent = {"goal": 0, "launcher_event": 0}  # against the services' received.<topic>
        self._done = None
        self._resets = 0
        self._latched_goal: bytes | None = None
        self._latched_reset: dict | None = None
        self._queryables = []
        self._engaged = False

    def open(self) -> Operator:
        """The session and the latches' queryables (RouterUnreachable when no router answers)."""
        self.session = open_session(self.cfg)
        self._queryables = [self.session.declare_queryable(self.key("goal"), self._answer_goal),
                            self.session.declare_queryable(self.key("launcher_event"), self._answer_reset)]
        return self

    def close(self) -> None:
        if self.session is not None:
            self._done = None
            for q in self._queryables:
                q.undeclare()
            self._queryables = []
            self.session.close()
            self.session = None

    def check_alive(self) -> None:
        """Called while waiting for the result: raise when the episode can no longer end (Stack: the
        sim's process died, the supervisor gave up). Here: nothing to watch."""

    # --- the latch: what a restarted service asks for -----------------------------------------------------

    def _answer_goal(self, query) -> None:
        if self._latched_goal is not None:
            query.reply(self.key("goal"), self._latched_goal)

    def _answer_reset(self, query) -> None:
        params = dict(p.split("=", 1) for p in str(query.parameters).split(";") if "=" in p)
        latch = self._latched_reset
        if latch is not None and params.get("service") in latch["targets"]:
            query.reply(self.key("launcher_event"), encode(SimEvent(header=Header(self.cfg["vehicle"]), event="reset",
                                                                    result=latch)))

    def key(self, topic: str) -> str:
        return keys.key(self.cfg["vehicle"], topic)

    def publish_goal(self, scene) -> None:
        o = scene.origin
        lat, lon, alt = enu_to_geodetic(scene.goal.position, o.lat, o.lon, o.alt)
        goal = Goal(header=Header(self.cfg["vehicle"], 0, 0, "wgs84"), lat_deg=lat, lon_deg=lon, alt_amsl=alt,
                    radius_m=scene.goal.radius)
        self._latched_goal = encode(goal)
        self.session.put(self.key("goal"), self._latched_goal, congestion_control=zenoh.CongestionControl.BLOCK)
        self.sent["goal"] += 1

    def begin(self, scene, goal_timeout_s: float = 10.0) -> None:
        """Publish the goal, wait until control has taken it, then start the episode.

        Taken = control's goal count went up: the count survives resets, so "> 0" would let the
        second episode start before control has its goal, and its first frames would hover."""
        self.watch_done()
        goals = lambda: self.stats(0.5).get("control", {}).get("counters", {}).get("goal.accepted", 0)  # noqa: E731
        before = goals() if "control" in self.services else 0
        deadline = time.monotonic() + goal_timeout_s
        while True:
            self.publish_goal(scene)
            if "control" not in self.services or goals() > before:
                break
            if time.monotonic() > deadline:
                raise RuntimeError("control did not take the goal")
        if self.cfg["vehicle_io"]["backend"] == "mavlink" and "vehicle_io" in self.services:
            self.engage()
        self._event("start", {})

    def engage(self, timeout_s: float = 30.0, ready=lambda st: st.link == "ok" and not st.armed) -> None:
        """Ask vehicle_io to take control of the autopilot, once it reports the autopilot disarmed
        (after a reset the sim's autopilot reboots; engaging before its reboot shows would be
        undone by the next heartbeat)."""
        st = request_vehicle(self.session, self.cfg["vehicle"], "engage", timeout_s, ready=ready)
        if not st.engaged:
            raise RuntimeError(f"vehicle_io could not engage: {st.error}")
        self._engaged = True

    def watch_done(self) -> None:
        """Subscribe to the sim's events, so wait_done() can hear the end of an episode someone else
        started (a sim with --autostart); begin() does this itself."""
        if self._done is None:
            self._done = self.session.declare_subscriber(self.key("sim_event"), zenoh.handlers.FifoChannel(8))

    def wait_done(self, on_done_timeout_s: float, observer=None) -> dict:
        done = self._done
        deadline = time.monotonic() + on_done_timeout_s
        while time.monotonic() < deadline:
            s = done.handler.try_recv()
            if s is not None:
                try:
                    ev = decode(s.payload.to_bytes(), SimEvent)
                except DecodeError:
                    continue
                if ev.event == "done":
                    return ev.result
            self.check_alive()
            if observer is not None:
                observer()
            time.sleep(0.01)
        raise TimeoutError(f"no result within {on_done_timeout_s:.0f} s")

    def stats(self, timeout_s: float = 2.0, trace: bool = False) -> dict:
        """Counters and stage timings of every running service, by service name; with trace, also
        each service's per-frame events ({stage: [[seq, wall ns], ...]}, see Counters.trace)."""
        out = {}
        # one query per service, not one on */stats: the router's access control lets each service
        # answer on its own key only, and a wildcard query is not within it
        pending = [self.session.get(keys.stats(self.cfg["vehicle"], s) + ("?trace" if trace else ""),
                                    timeout=timeout_s) for s in topics.SERVICES]
        for reply in (r for replies in pending for r in replies):
            if reply.ok is not None:
                try:
                    st = decode(reply.ok.payload.to_bytes(), Stats)
                except DecodeError:
                    continue
                out[st.service] = {"counters": st.counters, "timings": st.timings}
                if trace:
                    out[st.service]["trace"] = st.trace
        return out

    def _event(self, event: str, payload: dict) -> None:
        self.session.put(self.key("launcher_event"), encode(SimEvent(header=Header(self.cfg["vehicle"]),
                                                                     event=event, result=payload)))
        self.sent["launcher_event"] += 1

    def _await_resets(self, services, n: int, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while True:
            stats = self.stats(0.5)
            late = [s for s in services if stats.get(s, {}).get("counters", {}).get("episode", 0) < n]
            if not late:
                return
            if time.monotonic() > deadline:
                raise RuntimeError(f"no reset from {late} within {timeout_s:.0f} s")
            time.sleep(0.05)

    def reset(self, scene, run: str | None = None, policy: dict | None = None, timeout_s: float = 60.0) -> None:
        """Next episode in the running processes: the sim loads `scene` (a Scene, or a file read here)
        first (perception then asks it for the new buildings), then every other service starts afresh,
        control with `policy`. The sim is sent the scene itself, never a path, and writes its outputs
        into `run` (a relative name such as fsvs/head_on) under the out folder it was started with, or
        into that folder itself without one."""
        if run is not None and (bad := run_problem(run)):
            raise ValueError(bad)  # here, at once: the sim would refuse it, and we would wait out timeout_s
        sc = scene if isinstance(scene, Scene) else load_scene(scene)
        n = self._resets + 1
        self._latched_goal = None  # the last episode's goal: a control asking now must wait for the new one
        self._event("reset", {"scene": scene_to_dict(sc), "run": run, "targets": ["sim_bridge"], "episode": n})
        self._await_resets(["sim_bridge"], n, timeout_s)
        others = [s for s in self.services if s != "sim_bridge"]
        self._latched_reset = {"policy": policy or {}, "targets": others, "episode": n}
        self._event("reset", self._latched_reset)
        self._await_resets(others, n, timeout_s)
        self._resets = n
        self.scene = scene


def envelope_summary(control: dict, before: dict | None = None) -> dict:
    """For result.json, from control's stats (less those `before` the episode, on a reused stack):
    the time the vehicle held because the loop was overloaded (control's gauge of this episode), its
    hold, retreat and turn commands, and how often each envelope rule cut a command
    (services/control/envelope.py)."""
    c, b = control.get("counters", {}), (before or {}).get("counters", {})

    def n(key: str) -> int:
        return c.get(key, 0) - b.get(key, 0)
    cuts = {k.split(".", 1)[1]: n(k) for k in sorted(c) if k.startswith("envelope.") and n(k)}
    return {"overload_s": round(c.get("overload_ms", 0) / 1e3, 2), "hold_commands": n("mode.hold"),
            "retreat_commands": n("mode.retreat"), "turn_commands": n("mode.turn"), "cuts": cuts}


class Stack(Operator):
    """Router and services for one vehicle, supervised (`restart`: a RestartPolicy, or None to let
    a death stand). Use as a context manager: every child is stopped on exit.

    The stack latches what a service hears only once, so a restarted one can ask for it: the goal
    (a queryable on the goal key) and the episode's reset (a queryable on the launcher event key)."""

    def __init__(self, cfg: dict, scene: str, out_dir: str | Path, port: int | None = None,
                 services=SERVICES, extra_args: dict | None = None, restart: RestartPolicy | None = DEFAULT_RESTART,
                 echo: bool = False, reengage: bool = True, sim_out: str | Path | None = None):
        self.secrets = secrets_dir(cfg)
        if self.secrets:  # the launcher itself is the operator
            cfg = dict(cfg, zenoh=dict(cfg["zenoh"], config_file=str(self.secrets / "operator.json5")))
        super().__init__(cfg, services)
        self.scene = scene
        self.out = Path(out_dir)
        self.sim_out = Path(sim_out) if sim_out is not None else self.out  # the sim's --out: runs go under it
        self._fixed_port = port is not None
        self.port = port or free_port()
        self.extra_args = extra_args or {}
        self.procs: dict[str, subprocess.Popen] = {}
        self._logs = []
        self._argv: dict[str, list[str]] = {}
        self.restart_policy = restart
        self.supervisor: Supervisor | None = None
        self.events: list[dict] = []
        self._echo = echo
        self._t0 = time.monotonic()
        self._reengage_after_restart = reengage
        self._cpu_group: str | None = None

    @property
    def endpoint(self) -> str:
        """The router's, on loopback: tls/ with secrets (their certificate names 127.0.0.1), else tcp/."""
        return f"{'tls' if self.secrets else 'tcp'}/127.0.0.1:{self.port}"

    def _env(self, name: str) -> dict:
        """Children read the launcher's resolved config, so a --set given here reaches every process;
        with secrets, each its own role's Zenoh config."""
        env = dict(os.environ)
        env.update(SKYSERVO_CONFIG=str(self.out / "config.yaml"), SKYSERVO_ROUTER=self.endpoint,
                   SKYSERVO_VEHICLE=self.cfg["vehicle"], SKYSERVO_TIMING=self.cfg["timing"]["mode"],
                   PYTHONUNBUFFERED="1")
        env.pop("ZENOH_CONFIG", None)
        if self.secrets and name != "router":
            env["ZENOH_CONFIG"] = str(self.secrets / f"{name}.json5")
        # four single-threaded processes share two cores: BLAS thread pools only fight each other
        env.setdefault("OPENBLAS_NUM_THREADS", "1")
        env.setdefault("OMP_NUM_THREADS", "1")
        env.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # a spinning OpenMP wait steals the other services' core
        return env

    def _spawn(self, name: str, argv: list[str], append: bool = False) -> int:
        """Start one child; returns where its output starts in its log (a restart appends to it)."""
        path = self.out / "logs" / f"{name}.log"
        log = open(path, "a" if append else "w")
        if append:
            log.write(f"--- restarted by the supervisor at t={time.monotonic() - self._t0:.2f} s ---\n")
            log.flush()
        start = log.tell()
        self._logs.append(log)
        self._argv[name] = argv
        self.procs[name] = subprocess.Popen(argv, env=self._env(name), stdout=log, stderr=subprocess.STDOUT,
                                            cwd=Path(__file__).resolve().parents[2])
        return start

    def _start_router(self, fixed_port: bool, attempts: int = 3) -> None:
        """Start the router and wait for its own 'listening' line: a port that merely accepts could be
        another run's router, and a free port can be taken between picking and binding it."""
        for _ in range(attempts):
            conf = ["--config", str(self.secrets / "router.json5")] if self.secrets else []
            argv = [sys.executable, "-m", "deploy.stack.router", "--listen", self.endpoint] + conf
            start = self._spawn("router", argv,
                                append="router" in self._argv)
            log = self.out / "logs" / "router.log"
            deadline = time.monotonic() + 20.0
            while time.monotonic() < deadline and self.procs["router"].poll() is None:
                with open(log, "rb") as f:
                    f.seek(start)
                    if b"listening on" in f.read():
                        return
                time.sleep(0.05)
            router = self.procs.pop("router")
            router.kill()
            if router.wait() == 2:  # it refused its settings: another port would not change its mind
                raise RuntimeError(f"router did not start: {self.last_log_line('router')}")
            if fixed_port:
                break
            self.port = free_port()
        raise RuntimeError(f"router did not come up on {self.endpoint}; see {self.out / 'logs' / 'router.log'}")

    def start(self, token_timeout_s: float = 60.0) -> Stack:
        try:
            return self._start(token_timeout_s)
        except BaseException:
            self.stop()  # __exit__ does not run when __enter__ raises: never leave children behind
            raise

    def _start(self, token_timeout_s: float) -> Stack:
        self.cfg = config.validate(self.cfg)  # as given, or as a tool changed it: checked before anything starts
        sched = self.cfg["scheduling"]
        if sched["cpus"] % 1 and not sched["cpu_group"]:  # a quota of this stack's own, removed at stop
            self._cpu_group = f"skyservo-{self.cfg['vehicle']}-{os.getpid()}"
            self.cfg = dict(self.cfg, scheduling=dict(sched, cpu_group=self._cpu_group))
        (self.out / "logs").mkdir(parents=True, exist_ok=True)
        self._write_config()  # the router reads its scheduling from it
        self._start_router(self._fixed_port)
        # the endpoint really used: the port may have changed since the config was written
        self._write_config()
        for name in self.services:
            argv = [sys.executable, "-m", MODULES[name]]
            if name == "sim_bridge":
                argv += ["--scene", str(self.scene), "--out", str(self.sim_out.resolve())]
            argv += self.extra_args.get(name, [])
            self._spawn(name, argv)
        self.open()
        missing = self._await_up(token_timeout_s)
        dead = {n: p.returncode for n, p in self.procs.items() if p.poll() is not None}
        if missing or dead:
            why = "; ".join(f"{n} exited ({c}): {self.last_log_line(n)}" for n, c in dead.items())
            raise RuntimeError(f"stack did not come up: {why or 'missing tokens ' + str(sorted(missing))}; "
                               f"logs in {self.out / 'logs'}")
        if self.restart_policy is not None:
            names = [n for n in RESTARTABLE if n in self.procs]
            self.supervisor = Supervisor(self.procs, names, self._respawn, self.restart_policy, self._on_event)
            self.supervisor.start()
        return self

    def _write_config(self) -> None:
        self.cfg = dict(self.cfg, zenoh=dict(self.cfg["zenoh"], router=self.endpoint))
        (self.out / "config.yaml").write_text(yaml.safe_dump(self.cfg, sort_keys=False))

    def _await_up(self, timeout_s: float) -> set[str]:
        """Liveliness tokens of every service, but stop waiting as soon as one has exited: a service
        that cannot start says so on its last log line within a second or two."""
        deadline = time.monotonic() + timeout_s
        missing = set(self.services)
        while missing and time.monotonic() < deadline:
            missing = wait_for_tokens(self.session, self.cfg["vehicle"], sorted(missing), 0.5)
            if any(p.poll() is not None for p in self.procs.values()):
                break
        return missing

    def last_log_line(self, name: str) -> str:
        lines = [ln for ln in (self.out / "logs" / f"{name}.log").read_text(errors="replace").splitlines() if ln]
        return lines[-1] if lines else "(no output)"

    # --- supervision -----------------------------------------------------------------------------------

    def _respawn(self, name: str) -> None:
        if name == "router":
            self._start_router(fixed_port=True, attempts=1)
        else:
            self._spawn(name, self._argv[name], append=True)

    def _on_event(self, ev: dict) -> None:
        ev = {"t_s": round(time.monotonic() - self._t0, 3), **ev}
        self.events.append(ev)
        with open(self.out / "logs" / "supervisor.log", "a") as f:
            f.write(json.dumps(ev) + "\n")
        if self._echo:
            print(f"supervisor: {_describe(ev)}", file=sys.stderr, flush=True)
        if ev["event"] == "restarted" and ev["service"] == "vehicle_io" and self._engaged \
                and self._reengage_after_restart:
            # this stack is the operator and engaged it before; vehicle_io itself never re-engages
            # after a restart (reengage=False: it waits for `skyservo engage`)
            threading.Thread(target=self._reengage, daemon=True).start()

    def _reengage(self) -> None:
        try:
            self.engage(ready=lambda st: st.link == "ok")  # in flight: the autopilot is armed, holding
            self._on_event({"event": "reengaged", "service": "vehicle_io"})
        except RuntimeError as e:
            self._on_event({"event": "reengage_failed", "service": "vehicle_io", "error": str(e)})

    def supervision(self) -> dict:
        """For result.json: restarts per service, whether the supervisor gave up, every event."""
        base = self.supervisor.summary() if self.supervisor else {"restarts": {}, "gave_up": None}
        return {**base, "events": list(self.events)}

    def check(self) -> None:
        """Raise GaveUp once the supervisor has stopped restarting a service."""
        if self.supervisor is not None and self.supervisor.gave_up:
            raise GaveUp(self.supervisor.gave_up)

    def check_alive(self) -> None:
        if self.procs["sim_bridge"].poll() is not None:
            raise RuntimeError(f"sim_bridge exited ({self.procs['sim_bridge'].returncode}) before finishing: "
                               f"{self.last_log_line('sim_bridge')}")
        self.check()

    def fly(self, scene, on_done_timeout_s: float, observer=None) -> dict:
        """begin(), then wait for the sim's result; observer() is called between polls."""
        before = self.stats().get("control", {})  # a reused stack's counters run on across episodes
        self.begin(scene)
        result = self.wait_done(on_done_timeout_s, observer)
        result["supervisor"] = self.supervision()
        result["envelope"] = envelope_summary(self.stats().get("control", {}), before)
        return result

    def kill(self, name: str) -> None:
        self.procs[name].send_signal(signal.SIGKILL)
        self.procs[name].wait()

    def stop(self) -> None:
        if self.supervisor is not None:
            self.supervisor.stop()  # first: nothing may be restarted while the stack stops
        self.close()
        order = [n for n in self.procs if n != "router"] + (["router"] if "router" in self.procs else [])
        for name in order:
            p = self.procs[name]
            if p.poll() is None:
                p.terminate()
        for name in order:
            p = self.procs[name]
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for log in self._logs:
            log.close()
        self._logs.clear()
        if self._cpu_group:
            scheduling.remove_group(self._cpu_group)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()
