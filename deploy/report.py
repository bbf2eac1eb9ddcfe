"""What people look at after a flight: frames.gif, trajectory.png and the one-line summary."""
from __future__ import annotations

import csv
import gc
import shutil
import tempfile
from pathlib import Path

import cv2
import numpy as np
import zenoh

from common import keys, topics
from common.config import DEFAULTS
from common.messages import DecodeError, decode
from services.control.radial import desired_flow, radial_flow

LAM = float(DEFAULTS["control"]["policy"]["lam"])  # control's radial flow gain, for pictures of F*
_MALLOC_BOUNDED = False


def bound_malloc() -> bool:
    """Make this process give big blocks back to the OS (glibc only; once per process; True if set).

    A camera frame is 230 kB, a filmstrip frame 460 kB: above glibc's 128 kB mmap threshold, so
    each would be mmap()ed and unmapped when freed. But glibc raises the threshold to the largest
    block freed so far (up to 32 MB), after which every frame is carved out of the heap, between
    longer-lived small objects, and the heap keeps growing by fragmentation: the launcher gained
    ~2 MB a minute looping flights that way (149 -> 166 MB in 10 min). Setting the threshold by
    hand turns that adjustment off; a trim threshold of the same size returns a freed heap top."""
    global _MALLOC_BOUNDED
    if _MALLOC_BOUNDED:
        return True
    try:
        import ctypes
        libc = ctypes.CDLL("libc.so.6")
        m_trim_threshold, m_mmap_threshold = -1, -3
        ok = libc.mallopt(m_mmap_threshold, 128 * 1024) == 1 and libc.mallopt(m_trim_threshold, 128 * 1024) == 1
    except (OSError, AttributeError):
        return False
    _MALLOC_BOUNDED = ok
    return ok


class GifStream:
    """An animated GIF written frame by frame, each frame with its own palette: only the frame being
    encoded is ever in memory (imageio's GIF writer keeps every frame until it closes)."""

    def __init__(self, path: Path, fps: float = 5.0, loop: int = 0):
        self.path = Path(path)
        self.n = 0
        self._f = open(self.path, "wb")
        self._size: tuple[int, int] | None = None
        self._duration_ms = max(10, int(round(1000.0 / fps)))
        self._loop = loop

    def append(self, rgb: np.ndarray) -> None:
        from PIL import GifImagePlugin, Image
        if self._f is None:
            raise ValueError(f"{self.path} is closed")
        im = Image.fromarray(np.ascontiguousarray(rgb, dtype=np.uint8), "RGB")
        if self._size is None:
            self._size = im.size
            w, h = im.size
            # logical screen (no global colour table, 8-bit colour resolution), then loop forever
            self._f.write(b"GIF89a" + w.to_bytes(2, "little") + h.to_bytes(2, "little") + b"\x70\x00\x00")
            self._f.write(b"!\xff\x0bNETSCAPE2.0\x03\x01" + self._loop.to_bytes(2, "little") + b"\x00")
        elif im.size != self._size:
            im = im.resize(self._size)
        q = im.quantize(256, method=Image.Quantize.FASTOCTREE)
        for chunk in GifImagePlugin.getdata(q, duration=self._duration_ms, disposal=1, include_color_table=True):
            self._f.write(chunk)
        self.n += 1

    def close(self) -> None:
        if self._f is None:
            return
        if self.n == 0:
            self.append(np.zeros((240, 640, 3), np.uint8))
        self._f.write(b";")
        self._f.close()
        self._f = None


class FrameRecorder:
    """Listens to frames, masks and commands during a flight, in memory that does not grow with it.

    Filmstrip: every `every`-th frame beside its mask. With `gif_path`, each pair is drawn and appended
    to that GIF as it arrives. A long flight thins out so that no flight writes more than `max_frames`
    frames (~40-80 kB each) and the whole flight is in the GIF: the first max_frames/2 candidates
    are all kept, then max_frames/4 of every 2nd, max_frames/8 of every 4th, ... (at 10 Hz and
    every=3 each level covers another minute of flight).
    `pairs`: at most `keep_pairs` (seq, rgb, mask) pairs in memory, evenly thinned over the flight (the
    stride doubles each time the list fills): a filmstrip's few frames for the bench. Default 32
    without gif_path, none with it. Masks are kept as float16.
    Commands: each one is appended to `commands_path` as it arrives (to a temporary file without it,
    which write_commands() copies). close() finishes both files; call it after the last poll()."""

    IMAGE_BACKLOG = 8  # frames waiting for their mask; masks come a few frames late at most

    def __init__(self, session: zenoh.Session, vehicle: str, every: int = 3, max_frames: int = 400,
                 gif_path: Path | None = None, commands_path: Path | None = None, lam: float = LAM,
                 fps: float = 5.0, keep_pairs: int | None = None):
        bound_malloc()  # frames come and go at 10 Hz: see bound_malloc
        self.every, self.max_frames, self.lam = every, max_frames, lam
        self.keep_pairs = (32 if gif_path is None else 0) if keep_pairs is None else keep_pairs
        self._img = session.declare_subscriber(keys.key(vehicle, "image"), zenoh.handlers.FifoChannel(64))
        self._mask = session.declare_subscriber(keys.key(vehicle, "mask"), zenoh.handlers.FifoChannel(64))
        self._cmd = session.declare_subscriber(keys.key(vehicle, "command"), zenoh.handlers.FifoChannel(256))
        self._subs_open = True
        self.images: dict[int, np.ndarray] = {}
        self.pairs: list[tuple[int, np.ndarray, np.ndarray]] = []
        self.n_pairs = 0  # frame/mask pairs seen (every `every`-th frame)
        self.n_commands = 0
        self._pair_stride = 1
        self.gif = GifStream(gif_path, fps) if gif_path is not None else None
        self._gif_level, self._gif_k = 0, 0
        self._gif_quota = max(1, max_frames // 2)
        self.commands_path = Path(commands_path) if commands_path is not None else None
        self._cmd_file = open(self.commands_path, "w") if self.commands_path is not None else \
            tempfile.TemporaryFile("w+")
        self._cmd_file.write(COMMANDS_HEADER)

    def close(self) -> None:
        """Stop listening, finish the GIF and commands.csv; safe to call twice."""
        if self._subs_open:
            self._subs_open = False
            for sub in (self._img, self._mask, self._cmd):
                try:
                    sub.undeclare()
                except Exception:  # the session may be closed already: its subscribers went with it
                    pass
        self.images.clear()
        if self.gif is not None:
            self.gif.close()
        gc.collect()  # the flight's cyclic garbage (PIL makes a class per GIF frame), before the next flight
        if self.commands_path is not None and not self._cmd_file.closed:
            self._cmd_file.close()

    def write_commands(self, path: Path) -> None:
        """commands.csv at `path`: the streamed file itself when it is `path`, else a copy of it."""
        if self.commands_path is not None and Path(path).resolve() == self.commands_path.resolve():
            if not self._cmd_file.closed:
                self._cmd_file.flush()
            return
        if self._cmd_file.closed:
            shutil.copyfile(self.commands_path, path)
            return
        self._cmd_file.flush()
        self._cmd_file.seek(0)
        with open(path, "w") as f:
            shutil.copyfileobj(self._cmd_file, f)
        self._cmd_file.seek(0, 2)

    def _gif_take(self) -> bool:
        if self.gif is None or self.gif.n >= self.max_frames:
            return False
        stride = 1 << self._gif_level
        take = self._gif_k % stride == stride - 1  # the stride's last: even spacing across a change of level
        self._gif_k += 1
        if take:
            self._gif_quota -= 1
            if self._gif_quota <= 0:
                self._gif_level += 1
                self._gif_k = 0
                self._gif_quota = max(1, self.max_frames >> (self._gif_level + 1))
        return take

    def _add_pair(self, seq: int, img: np.ndarray, mask: np.ndarray) -> None:
        k = self.n_pairs
        self.n_pairs += 1
        if self._gif_take():
            self.gif.append(filmstrip_frame(img, mask, seq, self.lam))
        if self.keep_pairs > 0 and k % self._pair_stride == 0:
            self.pairs.append((seq, img, mask.astype(np.float16)))
            if len(self.pairs) >= self.keep_pairs and self.keep_pairs > 1:
                self.pairs = self.pairs[::2]
                self._pair_stride *= 2

    def poll(self) -> None:
        if not self._subs_open:
            return
        rows = []
        while (s := self._cmd.handler.try_recv()) is not None:
            try:
                c = decode(s.payload.to_bytes(), topics.TOPICS["command"].type)
            except DecodeError:
                continue
            rows.append(COMMANDS_ROW % (c.answers_seq, c.mode, c.failsafe, c.vx, c.vy, c.vz, c.yaw_rate))
        if rows and not self._cmd_file.closed:
            self._cmd_file.write("".join(rows))
            self._cmd_file.flush()
            self.n_commands += len(rows)
        while (s := self._img.handler.try_recv()) is not None:
            try:
                m = decode(s.payload.to_bytes(), topics.TOPICS["image"].type)
            except DecodeError:
                continue
            if m.header.seq % self.every == 0:
                self.images[m.header.seq] = m.data
                while len(self.images) > self.IMAGE_BACKLOG:  # the oldest frame's mask never came
                    del self.images[next(iter(self.images))]
        while (s := self._mask.handler.try_recv()) is not None:
            try:
                m = decode(s.payload.to_bytes(), topics.TOPICS["mask"].type)
            except DecodeError:
                continue
            img = self.images.pop(m.header.seq, None)
            if img is not None:
                self._add_pair(m.header.seq, img, m.probabilities())
                for k in [k for k in self.images if k < m.header.seq]:  # older frames: their mask was skipped
                    del self.images[k]


COMMANDS_HEADER = "seq,mode,failsafe,vx,vy,vz,yaw_rate\n"
COMMANDS_ROW = "%d,%s,%d,%.4f,%.4f,%.4f,%.4f\n"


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
            h = decode(s.payload.to_bytes(), topics.TOPICS["clock"].type)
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


def filmstrip_frame(rgb: np.ndarray, mask: np.ndarray, seq: int, lam: float = LAM,
                    step: int = 16) -> np.ndarray:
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


def write_gif(pairs, path: Path, lam: float = LAM, fps: float = 5.0) -> None:
    """frames.gif from (seq, rgb, mask) pairs, one frame at a time (see GifStream)."""
    gif = GifStream(path, fps)
    try:
        for seq, rgb, m in pairs:
            gif.append(filmstrip_frame(rgb, m, seq, lam))
    finally:
        gif.close()


def read_trajectory(traj_csv: Path) -> np.ndarray:
    """trajectory.csv -> (n, 5) array of t, x, y, z, yaw (the columns after them, when there are any, are
    the attitude flown)."""
    with open(traj_csv) as f:
        rows = [[float(r[k]) for k in ("t", "x", "y", "z", "yaw")] for r in csv.DictReader(f)]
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
    gc.collect()  # a figure is a web of cycles: free it now, not at some later full collection


def summary_line(scene_name: str, r: dict) -> str:
    md = "none" if r["min_dist_m"] is None else f"{r['min_dist_m']:.2f}"
    return (f"{scene_name}: success={r['success']} collided={r['collided']} timeout={r['timeout']} "
            f"min_dist={md} m length={r['traj_length_m']:.1f} m sim={r['sim_time_s']:.1f} s "
            f"wall={r['wall_time_s']:.1f} s missed={r.get('missed_setpoints', 0)}{_envelope_words(r)}")


def _envelope_words(r: dict) -> str:
    env = r.get("envelope")
    if not env:
        return ""
    return f" overload={env['overload_s']:.1f} s retreats={env['retreat_commands']}"
