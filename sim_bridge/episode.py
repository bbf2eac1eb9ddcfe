"""One flight: trajectory record, goal / collision / timeout checks and the result files.

Outputs of write(out_dir): trajectory.csv (header t,x,y,z,yaw,roll,pitch,airspeed: ENU metres,
radians (roll and pitch in the FRD sense, 0 for the kinematic model), m/s; one row per physics
step), result.json and scene.yaml (the scene flown, as scene_to_dict).
min_dist_m is the minimum over recorded steps of the distance to any building surface
(null in JSON when the scene has no buildings).

Where they go is never a path from the wire: a reset may name a run (run_folder), a relative name
resolved under the out folder the sim was started with, and only inside it.
"""
from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import yaml

from .scene import Scene, scene_to_dict
from .vehicle import Vehicle

RUNNING, GOAL, COLLISION, TIMEOUT = "running", "goal", "collision", "timeout"
RUN_PART = re.compile(r"[A-Za-z0-9_.-]+")
MAX_RUN_CHARS = 200  # the bench's <method>/<scene> is a few dozen


def run_problem(run) -> str | None:
    """Why `run` cannot name a run folder, or None: parts of [A-Za-z0-9_.-] joined by '/', none
    of them '.' or '..', nothing absolute, at most MAX_RUN_CHARS characters."""
    if not isinstance(run, str):
        return f"run must be a string, got {type(run).__name__}"
    if not 0 < len(run) <= MAX_RUN_CHARS:
        return f"run must have 1 to {MAX_RUN_CHARS} characters, got {len(run)}"
    for part in run.split("/"):
        if not RUN_PART.fullmatch(part) or set(part) == {"."}:
            return (f"run {run!r}: expected a relative name of parts [A-Za-z0-9_.-] joined by '/', "
                    f"none of them '.' or '..' (part {part!r})")
    return None


def run_folder(root: Path | None, run) -> Path | None:
    """The folder a reset's outputs go to: `run` under `root` (the sim's start-time out folder), root
    itself when run is None; None when there is no root (nothing is written). ValueError for a bad
    name, or one that resolves outside root (a symbolic link inside it pointing out)."""
    if run is not None and (bad := run_problem(run)):
        raise ValueError(bad)
    if root is None or run is None:
        return root
    base = Path(root).resolve()
    path = (base / run).resolve()
    if not path.is_relative_to(base):
        raise ValueError(f"run {run!r} resolves to {path}, outside the out folder {base}")
    return path


class Episode:
    def __init__(self, scene: Scene, world, radius: float = Vehicle.RADIUS):
        # world: anything with clearance(pos) and collides(pos, radius) (sim_bridge.world.World).
        self.scene, self.world, self.radius = scene, world, float(radius)
        self.rows: list[tuple[float, ...]] = []
        self.min_dist = math.inf
        self.traj_length = 0.0
        self.status = RUNNING
        self._last: np.ndarray | None = None
        self.goal_error: float | None = None

    @property
    def steps(self) -> int:
        return len(self.rows)

    @property
    def sim_time(self) -> float:
        return self.rows[-1][0] if self.rows else 0.0

    def record(self, t: float, pos, yaw: float, roll: float = 0.0, pitch: float = 0.0, airspeed: float = 0.0) -> None:
        """Log one physics step (t s, ENU position, yaw_enu, roll, pitch rad, airspeed m/s) and update
        clearance / length."""
        pos = np.asarray(pos, dtype=np.float64)
        self.rows.append((float(t), float(pos[0]), float(pos[1]), float(pos[2]), float(yaw), float(roll),
                          float(pitch), float(airspeed)))
        self.min_dist = min(self.min_dist, float(self.world.clearance(pos)))
        if self._last is not None:
            self.traj_length += float(np.linalg.norm(pos - self._last))
        self._last = pos.copy()

    def check(self, pos, believed=None) -> str:
        """Status after the last record: 'collision' beats 'goal' beats 'timeout'. Terminal states stick.
        believed: where the vehicle's own estimate puts it (world.estimate), which decides the goal as
        it decides a mission's arrival: a GPS off by metres cannot put the truth within a 3 m goal on
        purpose. goal_error_m keeps the truth's distance from the goal at that moment."""
        if self.status != RUNNING:
            return self.status
        pos = np.asarray(pos, dtype=np.float64)
        goal = np.asarray(self.scene.goal.position)
        judged = pos if believed is None else np.asarray(believed, dtype=np.float64)
        if self.world.collides(pos, self.radius):
            self.status = COLLISION
        elif np.linalg.norm(judged - goal) <= self.scene.goal.radius:
            self.status = GOAL
            self.goal_error = float(np.linalg.norm(pos - goal))
        elif self.sim_time >= self.scene.time_limit_s:
            self.status = TIMEOUT
        return self.status

    def result(self, wall_time_s: float) -> dict:
        return {
            "scene": self.scene.name,
            "success": self.status == GOAL,
            "reached_goal": self.status == GOAL,
            "collided": self.status == COLLISION,
            "timeout": self.status == TIMEOUT,
            "min_dist_m": self.min_dist if math.isfinite(self.min_dist) else None,
            "traj_length_m": self.traj_length,
            "sim_time_s": self.sim_time,
            "wall_time_s": float(wall_time_s),
            "steps": self.steps,
            **self.ground_speed(),
            **self.attitude_flown(),
            "goal_error_m": None if self.goal_error is None else round(self.goal_error, 3),
        }

    def ground_speed(self) -> dict:
        """The horizontal speed actually flown, step by step (m/s): median, p90 and max."""
        if len(self.rows) < 2:
            return {"ground_speed_median_mps": None, "ground_speed_p90_mps": None, "ground_speed_max_mps": None}
        r = np.asarray(self.rows)
        dt = np.diff(r[:, 0])
        v = np.hypot(np.diff(r[:, 1]), np.diff(r[:, 2]))[dt > 0] / dt[dt > 0]
        return {"ground_speed_median_mps": round(float(np.median(v)), 3),
                "ground_speed_p90_mps": round(float(np.percentile(v, 90)), 3),
                "ground_speed_max_mps": round(float(v.max()), 3)}

    def attitude_flown(self) -> dict:
        """The tilt flown (degrees of pitch, magnitude: median and p95, and the largest tilt) and the top
        airspeed; all zero tilt for the kinematic model."""
        if not self.rows:
            return {"pitch_median_deg": None, "pitch_p95_deg": None, "tilt_max_deg": None, "airspeed_max_mps": None}
        r = np.asarray(self.rows)
        pitch = np.degrees(np.abs(r[:, 6]))
        tilt = np.degrees(np.arccos(np.clip(np.cos(r[:, 5]) * np.cos(r[:, 6]), -1.0, 1.0)))
        return {"pitch_median_deg": round(float(np.median(pitch)), 2),
                "pitch_p95_deg": round(float(np.percentile(pitch, 95)), 2),
                "tilt_max_deg": round(float(tilt.max()), 2), "airspeed_max_mps": round(float(r[:, 7].max()), 3)}

    def write(self, out_dir, wall_time_s: float, extra: dict | None = None) -> dict:
        """Write trajectory.csv, result.json (result + extra), scene.yaml into out_dir; returns the result."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        with open(out / "trajectory.csv", "w", encoding="utf-8") as f:
            f.write("t,x,y,z,yaw,roll,pitch,airspeed\n")
            for row in self.rows:
                f.write("{:.4f},{:.4f},{:.4f},{:.4f},{:.5f},{:.5f},{:.5f},{:.3f}\n".format(*row))
        res = {**self.result(wall_time_s), **(extra or {})}
        (out / "result.json").write_text(json.dumps(res, indent=2) + "\n", encoding="utf-8")
        (out / "scene.yaml").write_text(yaml.safe_dump(scene_to_dict(self.scene), sort_keys=False), encoding="utf-8")
        return res
