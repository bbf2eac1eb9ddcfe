"""Cost per simulated second of each airframe model tried, as ratios in one run (ABBA rounds).

    python -m deploy.studies.airframe_cost [--rounds 6] [--seconds 20] [--flights N --scene FILE]

Each model flies the same setpoint sequence (a 4 m/s step, a turn, a climb, a stop) for --seconds
of simulated time; the study times it and reports CPU seconds per simulated second and the ratio to
the kinematic point. Candidates:
- kinematic: sim_bridge/vehicle.py, the first-order point;
- rigid: sim_bridge/airframe.py, the rigid body integrated by our own semi-implicit Euler;
- pybullet: the same body and the same flight controller, integrated by pybullet's own dynamics
  (forces and torques applied to a body each step, as gym-pybullet-drones does) in a DIRECT client;
  it also reports how far its trajectory ends from the rigid one's (same physics, other integrator).
RotorPy was not tried: its install pulls pandas, cvxopt, gymnasium and matplotlib into the sim and
its model is integrated by scipy's ODE solvers step by step, which costs more per step than either.
--flights N adds N rounds of whole lockstep flights of --scene through the stack (learned mask), the
kinematic point and the rigid airframe alternating (A B B A): the wall time per flight and the sim's
CPU seconds (sim_bridge and its render process), as ratios rigid / kinematic.
Writes airframe_cost.json and .png into --out.
"""
from __future__ import annotations

import copy
import math
import sys
import time
from pathlib import Path

import numpy as np

from deploy.args import Parser, positive
from deploy.bench import harness
from sim_bridge.airframe import GRAVITY, AirframeParams, RigidVehicle
from sim_bridge.pybullet_quiet import p
from sim_bridge.vehicle import Vehicle

FRAME_S = 0.05  # the sim steps its vehicle once per 20 Hz frame


def setpoint(t: float) -> tuple[float, float, float, float]:
    """A flight's worth of manoeuvres, repeating every 10 s."""
    t = t % 10.0
    if t < 3:
        return 4.0, 0.0, 0.0, 0.0
    if t < 5:
        return 4.0, 0.0, 0.0, 0.8
    if t < 7:
        return 2.0, 1.0, -1.0, 0.0
    return 0.0, 0.0, 0.0, 0.0


class PybulletRigid(RigidVehicle):
    """The rigid airframe with pybullet integrating the body (our controller, motors and drag)."""

    def __init__(self, position, yaw_enu: float = 0.0, **kw):
        self.client = p.connect(p.DIRECT)
        super().__init__(position, yaw_enu, **kw)

    def reset(self, position, yaw_enu: float = 0.0) -> None:
        super().reset(position, yaw_enu)
        c, pr = self.client, self.params
        p.resetSimulation(physicsClientId=c)
        p.setGravity(0, 0, -GRAVITY, physicsClientId=c)
        p.setTimeStep(self.substep, physicsClientId=c)
        shape = p.createCollisionShape(p.GEOM_SPHERE, radius=self.RADIUS, physicsClientId=c)
        self.body = p.createMultiBody(pr.mass_kg, shape, basePosition=list(position),
                                      baseOrientation=p.getQuaternionFromEuler([0, 0, yaw_enu]), physicsClientId=c)
        p.changeDynamics(self.body, -1, localInertiaDiagonal=list(pr.inertia_kgm2), linearDamping=0.0,
                         angularDamping=0.0, physicsClientId=c)

    def _integrate(self, thrust_cmd: float, torque_cmd: np.ndarray, h: float) -> None:
        c = self.client
        force = self._force(thrust_cmd, torque_cmd, h)
        p.applyExternalForce(self.body, -1, force.tolist(), self.position.tolist(), p.WORLD_FRAME, physicsClientId=c)
        # a base's torque in LINK_FRAME is applied in the world frame (a known pybullet quirk): turn it first
        p.applyExternalTorque(self.body, -1, (self.R @ self.torque).tolist(), p.WORLD_FRAME, physicsClientId=c)
        p.stepSimulation(physicsClientId=c)
        pos, q = p.getBasePositionAndOrientation(self.body, physicsClientId=c)
        v, w = p.getBaseVelocity(self.body, physicsClientId=c)
        self.position, self.velocity = np.array(pos), np.array(v)
        self.R = np.array(p.getMatrixFromQuaternion(q)).reshape(3, 3)
        self.rates = self.R.T @ np.array(w)

    def close(self) -> None:
        p.disconnect(physicsClientId=self.client)


def make(model: str):
    start = ([0.0, 0.0, 20.0], 0.0)
    if model == "kinematic":
        return Vehicle(*start)
    if model == "rigid":
        return RigidVehicle(*start)
    return PybulletRigid(*start)


def fly(model: str, seconds: float) -> dict:
    v = make(model)
    t0 = time.process_time()
    n = round(seconds / FRAME_S)
    for k in range(n):
        v.step(setpoint(k * FRAME_S), FRAME_S)
    cpu = time.process_time() - t0
    end = {"position": v.position.round(3).tolist(), "tilt_deg": round(math.degrees(math.acos(
        min(1.0, max(-1.0, v.R[2, 2])))), 2) if hasattr(v, "R") else 0.0}
    if hasattr(v, "close"):
        v.close()
    return {"cpu_per_sim_s": cpu / seconds, **end}


def flight(cfg: dict, scene: str, model: str, out: Path) -> dict:
    """One lockstep flight of scene with sim.vehicle_model = model: wall time and the sim's CPU."""
    from deploy.bench.latency import children, cpu_seconds
    from deploy.stack.launcher import Stack
    from sim_bridge.scene import load_scene
    c = copy.deepcopy(cfg)
    c["sim"]["vehicle_model"] = model
    with Stack(c, scene, out) as stack:
        sim = stack.procs["sim_bridge"].pid
        cpu0 = sum(filter(None, (cpu_seconds(p) for p in [sim, *children(sim)])))
        t0 = time.monotonic()
        result = stack.fly(load_scene(scene), on_done_timeout_s=900)
        wall = time.monotonic() - t0
        cpu = sum(filter(None, (cpu_seconds(p) for p in [sim, *children(sim)]))) - cpu0
    return {"wall_s": round(wall, 2), "sim_cpu_s": round(cpu, 2), "sim_time_s": result["sim_time_s"],
            "success": result["success"], "wall_per_sim_s": wall / max(result["sim_time_s"], 1e-9),
            "sim_cpu_per_sim_s": cpu / max(result["sim_time_s"], 1e-9)}


def run(*, rounds: int = 6, seconds: float = 20.0, flights: int = 0, scene: str = "scenes/head_on.yaml",
        out: str = "out/airframe_cost", config: harness.ConfigOptions = harness.LOCKSTEP) -> dict:
    """airframe_cost.json's content."""
    command = harness.command(parser(), locals())
    models = ("kinematic", "rigid", "pybullet")
    runs = harness.abba(models, rounds, lambda m, r: fly(m, seconds), "airframe models")
    med = harness.medians({m: [{"cpu_per_sim_s": r["cpu_per_sim_s"]} for r in rs] for m, rs in runs.items()})
    base = med["kinematic"]["cpu_per_sim_s"]
    gap = float(np.linalg.norm(np.subtract(runs["pybullet"][0]["position"], runs["rigid"][0]["position"])))
    rep = {"command": command, "physics_hz": AirframeParams().physics_hz, "simulated_s": seconds,
           "cpu_ms_per_sim_s": {m: round(1e3 * med[m]["cpu_per_sim_s"], 2) for m in models},
           "ratio_to_kinematic": {m: round(med[m]["cpu_per_sim_s"] / base, 2) for m in models},
           "pybullet_vs_rigid_end_gap_m": round(gap, 3), "runs": runs}
    if flights:
        cfg = config.load(timing="lockstep", seed=0)
        cfg["perception"]["mask_backend"] = "learned"
        fl = harness.abba(("kinematic", "rigid"), flights,
                          lambda m, r: flight(cfg, scene, m, Path(out) / f"flight_{m}_{r}"), "lockstep flights")
        fm = harness.medians(fl)
        rep["flights"] = {"scene": scene, "runs": fl, "medians": fm,
                          "rigid_over_kinematic": harness.ratios(fm["rigid"], fm["kinematic"],
                                                                 ["wall_per_sim_s", "sim_cpu_per_sim_s"])}
    harness.write(out, "airframe_cost", rep, plot)
    for m in models:
        print(f"{m}: {rep['cpu_ms_per_sim_s'][m]} ms of CPU per simulated second "
              f"({rep['ratio_to_kinematic'][m]} x kinematic)")
    print(f"pybullet's integration ends {gap:.3f} m from ours after {seconds:g} s of the same flight")
    if flights:
        r = rep["flights"]["rigid_over_kinematic"]
        print(f"lockstep flights of {scene}, rigid / kinematic: wall time per simulated second x{r['wall_per_sim_s']}, "
              f"the sim's CPU per simulated second x{r['sim_cpu_per_sim_s']}")
    return rep


def plot(rep: dict, path) -> None:
    harness.ratio_bars(rep["ratio_to_kinematic"], "CPU per simulated second, x the kinematic point",
                       f"airframe models at {rep['physics_hz']:g} Hz physics", path)


def parser(ap: Parser | None = None) -> Parser:
    ap = ap or harness.parser("python -m deploy.studies.airframe_cost", __doc__)
    ap.add_argument("--seconds", type=positive, help="simulated seconds per run")
    ap.add_argument("--flights", type=int, help="rounds of whole lockstep flights through the stack (0: none)")
    ap.add_argument("--scene", help="the scene those flights fly")
    return harness.add_options(ap, run, rounds="rounds of the three models, alternating (ABBA)")


def main(argv=None) -> int:
    return harness.main(parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
