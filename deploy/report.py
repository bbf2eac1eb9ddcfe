"""What people look at after a flight: frames.gif, trajectory.png and the one-line summary."""
from __future__ import annotations

import csv
import math
from pathlib import Path

import cv2
import numpy as np
import zenoh

from common import keys
from common.messages import DecodeError, Header, Image, Mask, VelocityCommand, decode
from services.control.radial import desired_flow, radial_flow


class FrameRecorder:
    """Listens to frames, masks and commands: every `every`-th frame/mask pair for the filmstrip,
    every command (mode, velocity) for commands.csv."""

    def __init__(self, session: zenoh.Session, vehicle: str, every: int = 3, max_frames: int = 400):
        self.every, self.max_frames = every, max_frames
        self._img = session.declare_subscriber(keys.key(vehicle, "image"), zenoh.handlers.FifoChannel(64))
        self._mask = session.declare_subscriber(keys.key(vehicle, "mask"), zenoh.handlers.FifoChannel(64))
        self._cmd = session.declare_subscriber(keys.key(vehicle, "command"), zenoh.handlers.FifoChannel(256))
        self.images: dict[int, np.ndarray] = {}
        self.pairs: list[tuple[int, np.ndarray, np.ndarray]] = []
        self.commands: list[tuple] = []

    def close(self) -> None:
        for sub in (self._img, self._mask, self._cmd):
            sub.undeclare()

    def write_commands(self, path: Path) -> None:
        with open(path, "w") as f:
            f.write("seq,mode,failsafe,vx,vy,vz,yaw_rate\n")
            for row in self.commands:
                f.write("%d,%s,%d,%.4f,%.4f,%.4f,%.4f\n" % row)

    def poll(self) -> None:
        while (s := self._cmd.handler.try_recv()) is not None:
            try:
                c = decode(s.payload.to_bytes(), VelocityCommand)
            except DecodeError:
                continue
            self.commands.append((c.answers_seq, c.mode, c.failsafe, c.vx, c.vy, c.vz, c.yaw_rate))
        while (s := self._img.handler.try_recv()) is not None:
            try:
                m = decode(s.payload.to_bytes(), Image)
            except DecodeError:
                continue
            if m.header.seq % self.every == 0:
                self.images[m.header.seq] = m.data
        while (s := self._mask.handler.try_recv()) is not None:
            try:
                m = decode(s.payload.to_bytes(), Mask)
            except DecodeError:
                continue
            img = self.images.pop(m.header.seq, None)
            if img is not None and len(self.pairs) < self.max_frames:
                self.pairs.append((m.header.seq, img, m.probabilities()))
        for k in [k for k in self.images if k < (self.pairs[-1][0] if self.pairs else -1)]:
            del self.images[k]


class SimProgress:
    """tqdm bar of simulated seconds against the scene's time limit, fed by the sim clock."""

    def __init__(self, session: zenoh.Session, vehicle: str, time_limit_s: float, timing: str):
        from tqdm import tqdm
        self._sub = session.declare_subscriber(keys.key(vehicle, "clock"), zenoh.handlers.RingChannel(1))
        self._bar = tqdm(total=round(time_limit_s, 1), unit="sim s", desc="flight", leave=False, mininterval=1.0,
                         bar_format="{desc} {n:.1f}/{total} sim s |{bar}| {elapsed} {postfix}")
        self._t0_ns = None
        self._wall = timing == "realtime"

    def poll(self) -> None:
        s = self._sub.handler.try_recv()
        if s is None:
            return
        try:
            h = decode(s.payload.to_bytes(), Header)
        except DecodeError:
            return
        if self._t0_ns is None:
            self._t0_ns = h.stamp_ns if self._wall else 0
        self._bar.set_postfix_str(f"frame {h.seq}", refresh=False)
        self._bar.update(round((h.stamp_ns - self._t0_ns) * 1e-9 - self._bar.n, 1))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._bar.close()


def filmstrip_frame(rgb: np.ndarray, mask: np.ndarray, seq: int, lam: float = 10.0, step: int = 16) -> np.ndarray:
    """Camera with the mask tinted red | desired flow F* = R * M as arrows (u and v on one scale)."""
    h, w = mask.shape
    left = rgb.astype(np.float32)
    left[..., 0] = np.clip(left[..., 0] * (1 - 0.5 * mask) + 255 * 0.5 * mask, 0, 255)
    left = left.astype(np.uint8).copy()
    right = (0.4 * rgb).astype(np.uint8).copy()
    f = desired_flow(mask, radial_flow(h, w, lam))
    scale = step * 0.8 / max(lam, 1.0)  # |u| reaches lambda px: draw that as most of a grid cell
    for i in range(step // 2, h, step):
        for j in range(step // 2, w, step):
            if mask[i, j] > 0.5:
                u, v = f[i, j]
                cv2.arrowedLine(right, (j, i), (int(j + u * scale), int(i + v * scale)), (255, 220, 0), 1,
                                tipLength=0.3)
    cv2.putText(left, f"frame {seq}", (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1)
    cv2.putText(right, f"desired flow R*M (lambda {lam:g})", (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1)
    return np.concatenate([left, right], axis=1)


def write_gif(pairs, path: Path, lam: float = 10.0, fps: float = 5.0) -> None:
    import imageio.v2 as imageio
    frames = [filmstrip_frame(rgb, m, seq, lam) for seq, rgb, m in pairs]
    if not frames:
        frames = [np.zeros((240, 640, 3), np.uint8)]
    imageio.mimsave(path, frames, duration=1.0 / fps, loop=0)


def read_trajectory(traj_csv: Path) -> np.ndarray:
    """trajectory.csv -> (n, 5) array of t, x, y, z, yaw."""
    with open(traj_csv) as f:
        rows = [[float(x) for x in r.values()] for r in csv.DictReader(f)]
    return np.array(rows).reshape(-1, 5)


def draw_scene(ax, scene) -> None:
    """Footprints, start and goal on a top-down axis (ENU metres)."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon
    for b in scene.buildings:
        ax.add_patch(Polygon(b.corners_xy(), closed=True, fc="0.6", ec="k"))
    ax.plot(*scene.start.position[:2], "go", label="start")
    ax.add_patch(plt.Circle(scene.goal.position[:2], scene.goal.radius, color="r", alpha=0.4))
    ax.plot(*scene.goal.position[:2], "r*", ms=12, label="goal")
    ax.set_aspect("equal")
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")


def _fmt_m(v) -> str:
    return "nan" if v is None else f"{v:.1f}"


def plot_trajectory(scene, traj_csv: Path, result: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    t = read_trajectory(traj_csv)
    fig, (ax, az) = plt.subplots(1, 2, figsize=(11, 5), gridspec_kw={"width_ratios": [2, 1]})
    draw_scene(ax, scene)
    ax.plot(t[:, 1], t[:, 2], "b-", lw=1.5, label="flown")
    ax.legend(loc="best")
    ax.set_title(f"{scene.name}: success={result.get('success')} min dist {_fmt_m(result.get('min_dist_m'))} m "
                 f"length {_fmt_m(result.get('traj_length_m'))} m")
    az.plot(t[:, 0], t[:, 3], "b-")
    az.set_xlabel("t [s]")
    az.set_ylabel("z up [m]")
    az.grid(True)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def summary_line(scene_name: str, r: dict) -> str:
    md = "none" if r["min_dist_m"] is None else f"{r['min_dist_m']:.2f}"
    return (f"{scene_name}: success={r['success']} collided={r['collided']} timeout={r['timeout']} "
            f"min_dist={md} m length={r['traj_length_m']:.1f} m sim={r['sim_time_s']:.1f} s "
            f"wall={r['wall_time_s']:.1f} s missed={r.get('missed_setpoints', 0)}")
