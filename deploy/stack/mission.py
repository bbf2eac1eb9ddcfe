"""`skyservo health` and `skyservo mission`: a service's liveliness as an exit code, and one flight
run against services that are already up elsewhere (a compose stack, other hosts).

health: exits 0 while the service itself answers (its stats queryable) and is not stalled (its main
loop turned, and its newest input became a frame, within STALL_S), 1 otherwise, within about --timeout
seconds: the container healthcheck of every service. `router` is healthy when a client session opens.

mission: waits for the services' tokens, publishes the scene's goal and latches it (a control that
restarts asks for it), starts the episode, waits for the sim's 'done', then writes result.json,
trajectory.png next to the sim's trajectory.csv and scene.yaml. The sim writes those into its own
--out: give the mission the same folder (one mounted volume in the compose stack); a sim on another
host without a shared folder leaves only result.json here. Exit 0 when the flight reached the goal
without collision, 1 otherwise.
"""
from __future__ import annotations

import copy
import json
import sys
import time
from pathlib import Path

import zenoh

from common import keys, topics
from deploy.stack.launcher import Operator, envelope_summary

ROUTER = "router"


# --- traffic ----------------------------------------------------------------------------------------------

def traffic(stats: dict, operator_sent: dict) -> dict:
    """Every topic: what each subscriber received against what its putters (the services, and the
    operator) sent, from the services' sent.<topic> / received.<topic> counters. More received than
    sent is a message injected (by a client the access control should have stopped); fewer is a
    message lost (an access control that drops a role's own traffic, or a DROP stream under load:
    only lockstep, where every stream blocks, promises none)."""
    out = {"injected": [], "lost": []}
    for topic, row in topics.TOPICS.items():
        putters = [s for s in row.put if s in stats]
        sent = sum(stats[s]["counters"].get(f"sent.{topic}", 0) for s in putters) + operator_sent.get(topic, 0)
        if "operator" in row.put:
            putters.append("operator")
        for s in row.sub:
            if s not in stats or s in putters:
                continue
            got = stats[s]["counters"].get(f"received.{topic}", 0)
            if got != sent:
                out["injected" if got > sent else "lost"].append(
                    f"{topic}: {'+'.join(putters) or 'nobody'} sent {sent}, {s} received {got}")
    return out


# --- health -----------------------------------------------------------------------------------------------

# The longest a main loop may block by design is a lockstep wait (sim.lockstep_timeout_s: 10 s in the
# compose stack), plus a loaded machine's margin; longer, or an input without its frame as long, is a stall
STALL_S = 15.0


def asked_health(session: zenoh.Session, vehicle: str, service: str, timeout_s: float) -> dict | None:
    """The service's own answer (its counters with health.* ages, common/service.py), None without one.
    Not its liveliness token: that lives on Zenoh's threads and outlasts a stuck main loop."""
    return _counters(session, keys.stats(vehicle, service) + "?health", timeout_s)


def _counters(session: zenoh.Session, selector: str, timeout_s: float) -> dict | None:
    """The counters of the first Stats that answers `selector`, or None."""
    from common.messages import DecodeError, Stats, decode
    for reply in session.get(selector, timeout=timeout_s):
        if reply.ok is not None:
            try:
                return decode(reply.ok.payload.to_bytes(), Stats).counters
            except DecodeError:
                return None
    return None


def stalled(counters: dict, stall_s: float = STALL_S) -> str | None:
    """Why a service that answered is stalled, or None."""
    loop_s, wait_s = counters.get("health.loop_age_ms", 0) / 1e3, counters.get("health.input_wait_ms", 0) / 1e3
    if loop_s > stall_s:
        return f"its main loop has not turned for {loop_s:.1f} s"
    if wait_s > stall_s:
        return f"its newest input has waited {wait_s:.1f} s for its frame ({counters.get('frames', 0)} frames so far)"
    return None


def health(args, cfg) -> int:
    from common.bus import RouterUnreachable, client_config, open_session
    from deploy.security.rights import identity
    t0 = time.monotonic()
    cfg = copy.deepcopy(cfg)
    # half the budget to reach the router, the rest for the token query
    cfg["zenoh"]["connect_timeout_ms"] = int(min(cfg["zenoh"]["connect_timeout_ms"], args.timeout * 500))
    vehicle, router = cfg["vehicle"], cfg["zenoh"]["router"]
    try:
        session = open_session(cfg)
    except RouterUnreachable as e:  # and SessionRefused: it says which side refused what
        return _health_says(args, 1, f"{args.service}: {e}")
    who = identity(client_config(cfg))
    name = who.name or "this client"
    left = max(1.0, args.timeout - (time.monotonic() - t0))  # a loaded host: still one real query
    try:
        if args.service == ROUTER:
            if args.quiet:
                return 0
            if who.may("ask", vehicle, keys.stats(vehicle, ROUTER)) is False:  # asking would only wait
                return _health_says(args, 0, f"router at {router}: up ({name} may not ask its refusal counts; "
                                    "the operator's identity may)")
            counts = router_counts(session, vehicle, left)
            said = refusal_summary(counts) if counts is not None else \
                f"it did not answer router/stats ({name} may not ask, or the router is older)"
            return _health_says(args, 0, f"router at {router}: up; {said}")
        key = keys.stats(vehicle, args.service)
        counters = asked_health(session, vehicle, args.service, left)
    finally:
        session.close()
    where = f"{key} on {router}"
    if counters is None:
        if who.may("ask", vehicle, key) is False:
            return _health_says(args, 1, f"{args.service}: no answer ({where}): {name} may not ask it"
                                f"{f' ({who.note})' if who.note else ''}, so the router's access control withholds "
                                "the question whether or not the service runs; ask with the operator's identity or "
                                "the service's own")
        return _health_says(args, 1, f"{args.service}: no answer within {left:.1f} s: not running, or hung ({where})")
    why = stalled(counters, args.stall_s if getattr(args, "stall_s", None) else STALL_S)
    if why:
        return _health_says(args, 1, f"{args.service}: stalled: {why} ({where})")
    return _health_says(args, 0, f"{args.service}: answering, main loop turned {counters.get('health.loop_age_ms')} ms "
                        f"ago, {counters.get('frames', 0)} frames ({where})")


def router_counts(session: zenoh.Session, vehicle: str, timeout_s: float) -> dict | None:
    """The router's refusal and denial counters (deploy/stack/zenoh_log.py), or None if it did not answer."""
    return _counters(session, keys.stats(vehicle, ROUTER), timeout_s)


def refusal_summary(c: dict) -> str:
    """E.g. "refused 3 connections (TLS 2; authentication 1: camera 1), denied 104 messages (camera 104)"."""
    def by(prefix: str) -> str:
        return ", ".join(f"{k[len(prefix):]} {v}" for k, v in sorted(c.items())
                         if k.startswith(prefix) and ":" not in k)
    tls, auth, denied = c.get("refused.tls", 0), c.get("refused.auth", 0), c.get("denied", 0)
    refused = f"refused {tls + auth} connections (TLS {tls}; authentication {auth}" + \
        (f": {by('refused.auth.')})" if auth else ")")
    return f"{refused}, denied {denied} messages" + (f" ({by('denied.')})" if denied else "") + " since it started"


def _health_says(args, code: int, text: str) -> int:
    if not args.quiet:
        print(text, file=sys.stdout if code == 0 else sys.stderr, flush=True)
    return code


# --- mission ----------------------------------------------------------------------------------------------

class RemoteOperator(Operator):
    """An Operator whose check_alive() watches the sim's liveliness token instead of its process:
    the token's DELETE (the sim stopped or died) ends the wait at once."""

    def open(self) -> RemoteOperator:
        super().open()
        self._sim_token = self.session.liveliness().declare_subscriber(
            keys.alive(self.cfg["vehicle"], "sim_bridge"), zenoh.handlers.FifoChannel(16))
        return self

    def close(self) -> None:
        if self.session is not None:
            self._sim_token.undeclare()
        super().close()

    def check_alive(self) -> None:
        while "sim_bridge" in self.services and (s := self._sim_token.handler.try_recv()) is not None:
            if s.kind == zenoh.SampleKind.DELETE:
                raise RuntimeError("sim_bridge's liveliness token went away before the episode ended "
                                   "(the sim stopped or died; see its log)")


def judge(out: Path, scene, result: dict) -> tuple[bool, str]:
    """Success from the files, not only from the sim's word: the last trajectory point within the
    goal radius, and no collision in the result."""
    import numpy as np

    from deploy.report import read_trajectory
    traj_csv = out / "trajectory.csv"
    if not traj_csv.exists():
        return bool(result.get("success")), f"no {traj_csv} (the sim writes it into its own --out)"
    traj = read_trajectory(traj_csv)
    if len(traj) == 0:
        return False, f"{traj_csv} is empty"
    last = np.asarray(traj[-1][1:4], float)
    dist = float(np.linalg.norm(last - np.asarray(scene.goal.position, float)))
    ok = dist <= scene.goal.radius and not result.get("collided", True) and bool(result.get("success"))
    return ok, (f"last point {dist:.2f} m from the goal (radius {scene.goal.radius:g} m), "
                f"collided {result.get('collided')}, success {result.get('success')}")


def mission(args, cfg) -> int:
    from common.bus import wait_for_tokens
    from deploy.recording.recorder import recording
    from deploy.report import plot_trajectory, summary_line
    from sim_bridge.scene import load_scene
    scene = load_scene(args.scene)  # a bad file: exit 2 before anything else
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    services = [s for s in args.services.split(",") if s]
    t0 = time.monotonic()
    op = RemoteOperator(cfg, services).open()  # RouterUnreachable: one line, exit 1
    try:
        print(f"mission: waiting for {', '.join(services)} on {cfg['zenoh']['router']} (vehicle {cfg['vehicle']})",
              flush=True)
        missing = wait_for_tokens(op.session, cfg["vehicle"], services, args.wait)
        if missing:
            print(f"skyservo mission: no liveliness token from {', '.join(sorted(missing))} within {args.wait:g} s",
                  file=sys.stderr)
            return 1
        t_up = time.monotonic()
        try:
            with recording(cfg, args.record, op.session, scene, say=lambda text: print(text, flush=True)):
                op.begin(scene)
                print(f"mission: goal of {scene.name} accepted, episode started", flush=True)
                result = op.wait_done(args.timeout)
                time.sleep(0.5)  # the last commands and states are still on their way to the recorder
        except (RuntimeError, TimeoutError) as e:
            print(f"skyservo mission: {e}", file=sys.stderr)
            (out / "result.json").write_text(json.dumps({"scene": scene.name, "success": False, "error": str(e)},
                                                        indent=2) + "\n")
            return 1
        result["services"] = op.stats()
        result["envelope"] = envelope_summary(result["services"].get("control", {}))
    finally:
        op.close()
    result["mission"] = {"wait_for_services_s": round(t_up - t0, 2), "flight_wall_s": round(time.monotonic() - t_up, 2),
                         "router": cfg["zenoh"]["router"], "vehicle": cfg["vehicle"], "sent": dict(op.sent),
                         "traffic": traffic(result["services"], op.sent)}
    if result.get("scene") not in (None, scene.name):
        result["success"] = False
        result["mission"]["error"] = f"the sim flew scene {result.get('scene')!r}, the mission's is {scene.name!r}"
    ok, why = judge(out, scene, result)
    result["mission"]["judged"] = why
    if (out / "trajectory.csv").exists():
        plot_trajectory(scene, out / "trajectory.csv", result, out / "trajectory.png")
    (out / "result.json").write_text(json.dumps(result, indent=2) + "\n")
    print(summary_line(scene.name, result), flush=True)
    print(f"mission: {'success' if ok else 'FAILED'}: {why}", flush=True)
    return 0 if ok else 1
