"""Bounded memory: the demo's recorder streams to disk and keeps little in memory; the soak's RSS
sampler sees every process, grandchildren included."""
import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import imageio.v2 as imageio
import numpy as np
import pytest
import zenoh

from common.messages import Header, Image, Mask, VelocityCommand, encode
from deploy.report import FrameRecorder, GifStream, write_gif
from deploy.stack.launcher import Stack
from deploy.studies.soak import RssSampler, process_tree, rss_mb, summarize, table
from tests.helpers import stack_config

ROOT = Path(__file__).resolve().parents[2]
SCENES = ROOT / "scenes"


def _gif_frames(path: Path) -> list[np.ndarray]:
    return [np.asarray(f) for f in imageio.mimread(path, memtest=False)]


# --- RSS sampler ------------------------------------------------------------------------------------

PARENT = textwrap.dedent("""
    import multiprocessing, sys, time

    def hold(mb):
        block = bytearray(mb * 1024 * 1024)
        for i in range(0, len(block), 4096):
            block[i] = 1
        time.sleep(60)

    if __name__ == "__main__":
        p = multiprocessing.get_context("spawn").Process(target=hold, args=(80,), daemon=True)
        p.start()
        print("started", flush=True)
        time.sleep(60)
""")


def test_the_sampler_finds_a_services_render_child_and_reads_its_rss(tmp_path):
    """A service's multiprocessing child (as sim_bridge's render process) is found through
    /proc/<pid>/task/*/children, named by role, and its real RSS (80 MB touched) is read."""
    script = tmp_path / "parent.py"
    script.write_text(PARENT)
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "started"
        deadline, tree = time.monotonic() + 30, {}
        while time.monotonic() < deadline:
            tree = process_tree({"sim_bridge": proc.pid})
            if "sim_bridge.render" in tree and (rss_mb(tree["sim_bridge.render"]) or 0) > 80:
                break
            time.sleep(0.2)
        assert "sim_bridge.render" in tree, tree
        assert tree["sim_bridge"] == proc.pid
        assert rss_mb(tree["sim_bridge.render"]) > 80
        assert rss_mb(proc.pid) < 80  # the parent's own RSS, not the child's
        both = process_tree({"launcher": os.getpid(), "sim_bridge": proc.pid})  # as the soak calls it
        assert [n for n, pid in both.items() if pid == tree["sim_bridge.render"]] == ["sim_bridge.render"]
        sampler = RssSampler(lambda: {"sim_bridge": proc.pid}, interval_s=0.1)
        row = sampler.sample()
        assert row["sim_bridge.render"] > 80 and sampler.pids["sim_bridge.render"] == [tree["sim_bridge.render"]]
    finally:
        proc.kill()
        proc.wait()
    assert rss_mb(proc.pid) is None


def test_summary_judges_every_sample_after_the_reference_not_only_the_end():
    """Growth anywhere after 1 min fails though the end is back; a drop (a process restarted small)
    does not; the reference is the median of the half-minute from 1 min on, not one sample."""
    samples = [(float(t), {"a": 100.0 + (50.0 if t == 120 else 0.0), "b": 100.0 + 0.05 * t,
                           "c": 100.0 - (60.0 if t in (60, 150) else 0.0)}) for t in range(0, 181, 10)]
    s = summarize(samples, ref_s=60.0, tolerance=0.10)
    a, b, c = (s["processes"][k] for k in "abc")
    assert a["ref_mb"] == 100.0 and a["end_mb"] == 100.0 and a["change_pct"] == 0.0
    assert a["max_growth_pct"] == 50.0 and a["pass"] is False
    assert b["ref_mb"] == 103.8 and b["pass"] is True
    assert b["max_growth_pct"] == pytest.approx(100 * 5.2 / 103.75, abs=0.1)
    assert c["ref_mb"] == 100.0 and c["min_pct"] == -60.0 and c["pass"] is True
    assert s["pass"] is False
    assert "FAIL" in table(s) and "overall: FAIL" in table(s)
    grow = [(float(t), {"a": 100.0 * 1.002 ** t}) for t in range(0, 601, 5)]  # +0.2 %/s: fails
    assert summarize(grow)["pass"] is False


# --- recorder ---------------------------------------------------------------------------------------

@pytest.fixture
def bus(tmp_path):
    """A router and a launcher session, no services."""
    cfg = stack_config("lockstep")
    with Stack(cfg, SCENES / "empty.yaml", tmp_path / "stack", services=()) as stack:
        yield stack


def _publish_frame(stack, seq: int, mask: bool = True, h: int = 96, w: int = 128) -> None:
    v = stack.cfg["vehicle"]
    rng = np.random.default_rng(seq)
    rgb = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
    put = lambda topic, payload: stack.session.put(stack.key(topic), payload,  # noqa: E731
                                                   congestion_control=zenoh.CongestionControl.BLOCK)
    put("image", encode(Image(header=Header(v, seq, seq * 100_000_000, "camera"), data=rgb)))
    if mask:
        m = np.zeros((h, w), np.uint8)
        m[20:70, (seq % 60):(seq % 60) + 50] = 255
        put("mask", encode(Mask(header=Header(v, seq, seq * 100_000_000, "camera"), data=m)))


def _poll_until(rec, pred, timeout_s=5.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        rec.poll()
        if pred():
            return True
        time.sleep(0.01)
    return False


def test_a_long_flight_streams_a_bounded_gif_covering_all_of_it(bus, tmp_path):
    """600 frame/mask pairs (a 10-minute flight at every=3, 10 Hz, scaled down): the GIF on disk never
    holds more than max_frames frames but its last frame is from the second half; the recorder keeps
    at most keep_pairs pairs, spread over the flight, and a bounded backlog of unmatched frames."""
    gif = tmp_path / "frames.gif"
    rec = FrameRecorder(bus.session, bus.cfg["vehicle"], every=1, max_frames=40, gif_path=gif, keep_pairs=8)
    n = 600
    for seq in range(n):
        _publish_frame(bus, seq)
        if seq % 8 == 7:
            rec.poll()
        assert len(rec.pairs) < 8 and len(rec.images) <= rec.IMAGE_BACKLOG
    assert _poll_until(rec, lambda: rec.n_pairs == n), rec.n_pairs
    assert gif.stat().st_size > 0 and rec.gif.n <= 40  # streamed: on disk before close
    for seq in range(n, n + 50):  # frames whose mask never comes
        _publish_frame(bus, seq, mask=False)
        rec.poll()
    assert _poll_until(rec, lambda: max(rec.images, default=0) == n + 49)
    assert len(rec.images) <= rec.IMAGE_BACKLOG
    assert rec.pairs[0][0] == 0 and rec.pairs[-1][0] >= n // 2, [p[0] for p in rec.pairs]
    assert all(p[2].dtype == np.float16 and p[2].shape == (96, 128) for p in rec.pairs)
    rec.close()
    rec.close()  # twice is fine
    frames = _gif_frames(gif)
    assert len(frames) == rec.gif.n and 30 <= len(frames) <= 40
    assert frames[0].shape[:2] == (96, 256)
    assert len({f.tobytes() for f in frames}) == len(frames)  # no frame written twice


def test_the_gif_thinning_is_even_and_reaches_the_end():
    """The GIF's choice of pairs, without Zenoh: all of the first max/2, then ever sparser, evenly
    spaced, nothing beyond max_frames however long the flight."""
    class Counting(FrameRecorder):
        def __init__(self, max_frames):  # no subscribers: only the GIF's choice of pairs
            self.max_frames, self._gif_level, self._gif_k = max_frames, 0, 0
            self._gif_quota = max(1, max_frames // 2)
            self.gif = type("G", (), {"n": 0})()

    rec = Counting(400)
    taken = []
    for k in range(100_000):
        if rec._gif_take():
            taken.append(k)
            rec.gif.n += 1
    assert len(taken) <= 400
    assert taken[:200] == list(range(200))
    gaps = np.diff(taken)
    assert (gaps[1:] >= gaps[:-1]).all(), "the stride never shrinks"
    assert set(gaps[199:299]) == {2} and set(gaps[299:349]) == {4}
    assert len(taken) == 400 and taken[-1] > 3000  # 3000 pairs at every=3, 10 Hz: a 15-minute flight


def test_commands_csv_is_written_as_commands_come(bus, tmp_path):
    path = tmp_path / "commands.csv"
    rec = FrameRecorder(bus.session, bus.cfg["vehicle"], commands_path=path)
    v = bus.cfg["vehicle"]

    def send(seq):
        bus.session.put(bus.key("command"), encode(VelocityCommand(header=Header(v, seq, seq, "base_link"), vx=0.5,
                                                                   mode="goal", answers_seq=seq)),
                        congestion_control=zenoh.CongestionControl.BLOCK)

    lines = lambda: path.read_text().splitlines()  # noqa: E731
    for seq in range(30):
        send(seq)
    assert _poll_until(rec, lambda: len(lines()) == 31), len(lines())  # before close(): on disk already
    assert lines()[0] == "seq,mode,failsafe,vx,vy,vz,yaw_rate" and lines()[1].startswith("0,goal,0,0.5000")
    for seq in range(30, 40):
        send(seq)
    assert _poll_until(rec, lambda: len(lines()) == 41)
    rec.write_commands(path)  # the streamed file itself: nothing to copy
    rec.close()
    assert len(lines()) == 41 and rec.n_commands == 40
    # without a path the rows go to a temporary file and write_commands copies it (the old call site)
    rec2 = FrameRecorder(bus.session, bus.cfg["vehicle"])
    for seq in range(5):
        send(seq)
    assert _poll_until(rec2, lambda: rec2.n_commands == 5)
    rec2.close()
    rec2.write_commands(tmp_path / "copy.csv")
    assert len((tmp_path / "copy.csv").read_text().splitlines()) == 6


def test_write_gif_and_gif_stream_write_valid_gifs(tmp_path):
    rgb = np.zeros((48, 64, 3), np.uint8)
    rgb[:, :32] = (200, 40, 40)
    mask = np.zeros((48, 64), np.float32)
    mask[10:30, 20:40] = 1.0
    write_gif([(i, rgb, mask) for i in range(5)], tmp_path / "a.gif")
    frames = _gif_frames(tmp_path / "a.gif")
    assert len(frames) == 5 and frames[0].shape[:2] == (48, 128)
    assert abs(int(frames[0][40, 5, 0]) - 200) < 40  # the colour survives the per-frame palette
    write_gif([], tmp_path / "empty.gif")  # as before: one black frame
    assert len(_gif_frames(tmp_path / "empty.gif")) == 1
    g = GifStream(tmp_path / "b.gif", fps=10)
    g.append(rgb)
    g.append(np.zeros((10, 10, 3), np.uint8))  # another size is resized to the first's
    g.close()
    assert [f.shape[:2] for f in _gif_frames(tmp_path / "b.gif")] == [(48, 64), (48, 64)]


# --- end to end -------------------------------------------------------------------------------------

@pytest.mark.timeout(150)
def test_a_short_soak_end_to_end(tmp_path, capsys):
    """A real-time stack looping a short flight for 12 s: soak.json has several flights, samples of
    every process including the sim's render process, a summary and a plot; each flight's frames.gif
    and commands.csv were streamed."""
    from deploy.bench import harness
    from deploy.studies import soak
    scene = tmp_path / "short.yaml"
    scene.write_text((SCENES / "empty.yaml").read_text().replace("position: [40.0, 0.0, 10.0]",
                                                                 "position: [6.0, 0.0, 10.0]")
                     .replace("time_limit_s: 60", "time_limit_s: 20"))
    out = tmp_path / "soak"
    t0 = time.monotonic()
    # the tool, not the airframe: the level point flies the 6 m in a few seconds, so 12 s hold several
    level = harness.ConfigOptions(timing="realtime", set=("sim.vehicle_model=kinematic",))
    rep = soak.run(scene=str(scene), duration=12, interval=1, perception="oracle", out=str(out), config=level)
    printed = capsys.readouterr().out
    assert json.loads((out / "soak.json").read_text()) == json.loads(json.dumps(rep))  # what it wrote
    print(f"\nshort soak: {len(rep['flights'])} flights in {time.monotonic() - t0:.0f} s\n" + table(rep["summary"]))
    assert len(rep["flights"]) >= 2 and all(f["success"] for f in rep["flights"]), rep["flights"]
    procs = rep["summary"]["processes"]
    for name in ("launcher", "router", "sim_bridge", "sim_bridge.render", "perception", "control", "vehicle_io"):
        assert name in procs and procs[name]["max_mb"] > 10, (name, sorted(procs))
    assert len(rep["pids"]["sim_bridge.render"]) >= 2  # a new render process per reset, one name
    assert len(rep["samples"]) >= 8 and (out / "soak.png").stat().st_size > 10_000
    assert "overall:" in printed and "sim_bridge.render" in printed
    assert 1 <= len(_gif_frames(out / "flight" / "frames.gif")) <= 400
    assert len((out / "flight" / "commands.csv").read_text().splitlines()) > 10
    words = rep["command"].split()  # the command that reproduces it
    assert words[:3] == ["python", "-m", "deploy.studies.soak"] and words[words.index("--duration") + 1] == "12"
