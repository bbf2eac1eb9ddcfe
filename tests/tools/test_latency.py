"""skyservo latency: the per-frame join, percentiles and drop counts on synthetic traces, and one
short real-time flight through the CLI with a competing busy process."""
import json
from pathlib import Path

import numpy as np
import pytest

from deploy.bench.latency import held_speed
from deploy.bench.stages import analyze, dropped, first_events, frames, latencies_ms, summary

SCENES = Path(__file__).resolve().parents[2] / "scenes"
MS = 1_000_000


def _stats(rows: dict[int, dict[str, float]], counters=None) -> dict:
    """Stack.stats(trace=True) for frames given as {seq: {stage: ms after t=0}}, each stage in the
    service that traces it."""
    owner = {"camera": "sim_bridge", "applied": "sim_bridge", "flow": "perception", "mask": "perception",
             "command": "control", "setpoint": "vehicle_io"}
    out = {s: {"counters": dict((counters or {}).get(s, {})), "timings": {}, "trace": {}} for s in set(owner.values())}
    for seq, stages in rows.items():
        for stage, ms in stages.items():
            out[owner[stage]]["trace"].setdefault(stage, []).append([seq, int(ms * MS)])
    return out


def _frame(cam, flow, mask, command, setpoint, applied):
    return {"camera": cam, "flow": cam + flow, "mask": cam + mask, "command": cam + command,
            "setpoint": cam + setpoint, "applied": cam + applied}


def test_join_drops_and_percentiles_on_a_synthetic_trace():
    rows = {0: _frame(0, 10, 12, 20, 21, 30),
            1: {"camera": 50},                                      # perception skipped it
            2: _frame(100, 15, 14, 25, 27, 40),                     # mask before flow: control waits for both
            3: {k: v for k, v in _frame(150, 5, 6, 9, 10, 0).items() if k != "applied"},  # superseded in the sim
            4: _frame(200, 5, 6, 10, 11, 20),
            5: {"camera": 250}}                                     # still in flight when the trace was read
    stats = _stats(rows, {"perception": {"dropped.image": 3, "received.image": 9}, "control": {"dropped.frames": 2}})
    stats["sim_bridge"]["trace"]["applied"].append([0, 110 * MS])  # the sim flew frame 0's setpoint again later
    rep = analyze(stats)
    assert rep["dropped"] == {"flow": 1, "mask": 0, "command": 0, "setpoint": 0, "applied": 1, "counters": 5}
    assert rep["dropped_counters"] == {"control.dropped.frames": 2, "perception.dropped.image": 3}
    assert rep["end_to_end"] == {"p50_ms": 30.0, "p95_ms": 39.0, "p99_ms": 39.8, "max_ms": 40.0, "n": 3}
    assert rep["stages"]["applied"] == rep["end_to_end"]
    assert rep["stages"]["flow"]["n"] == 4 and rep["stages"]["setpoint"]["n"] == 4
    assert sorted(latencies_ms(frames(first_events(stats)))["perception"]) == [6.0, 6.0, 12.0, 15.0]
    assert rep["stages"]["control"]["max_ms"] == 10.0  # frame 2: command 25 - max(flow 15, mask 14)
    assert rep["trace_events"] == {"camera": 6, "flow": 4, "mask": 4, "command": 4, "setpoint": 4, "applied": 3}


def test_a_stage_missed_stops_the_frame_there():
    """A setpoint traced for a frame whose command is not is not that frame's answer."""
    rows = {0: _frame(0, 1, 2, 3, 4, 5), 1: {"camera": 50, "flow": 51, "mask": 52, "setpoint": 54, "applied": 55},
            2: _frame(100, 1, 2, 3, 4, 5)}
    fr = frames(first_events(_stats(rows)))
    assert set(fr[1]) == {"camera", "flow", "mask"}
    assert dropped(fr) == {"flow": 0, "mask": 0, "command": 1, "setpoint": 0, "applied": 0}
    assert len(latencies_ms(fr)["end_to_end"]) == 2


def test_increments_add_up_to_end_to_end_per_frame():
    rng = np.random.default_rng(0)
    rows = {k: _frame(k * 50.0, *np.cumsum(rng.uniform(0.5, 30.0, 5))) for k in range(300)}
    lat = latencies_ms(frames(first_events(_stats(rows))))
    parts = np.sum([lat[k] for k in ("perception", "control", "vehicle_io", "sim_apply")], axis=0)
    assert len(lat["end_to_end"]) == 300
    np.testing.assert_allclose(parts, lat["end_to_end"], atol=1e-5)
    np.testing.assert_allclose(lat["applied"], lat["end_to_end"])
    assert all(lat["flow"][i] <= lat["command"][i] <= lat["setpoint"][i] for i in range(300))


def test_summary_percentiles():
    assert summary(list(range(1, 101))) == {"p50_ms": 50.5, "p95_ms": 95.05, "p99_ms": 99.01, "max_ms": 100.0,
                                            "n": 100}
    assert summary([7.0]) == {"p50_ms": 7.0, "p95_ms": 7.0, "p99_ms": 7.0, "max_ms": 7.0, "n": 1}
    assert summary([])["n"] == 0 and summary([])["p50_ms"] is None


def test_held_speed_survives_millisecond_physics_steps(tmp_path):
    """Real-time physics steps can be 1 ms: per-row speeds would be rounding noise."""
    t = np.cumsum(np.where(np.arange(400) % 2, 0.049, 0.001))
    traj = tmp_path / "trajectory.csv"
    traj.write_text("t,x,y,z,yaw\n" + "".join(f"{a:.4f},{2 * a:.4f},0.0000,10.0000,0.00000\n" for a in t))
    h = held_speed(traj, [])
    assert h["source"] == "trajectory.csv" and h["median_mps"] == pytest.approx(2.0, abs=0.01)
    assert h["p10_mps"] == pytest.approx(2.0, abs=0.05)
    assert held_speed(tmp_path / "none.csv", [0.0, 1.0, 2.0, 2.0, 2.0]) == {"median_mps": 2.0, "p10_mps": 0.4,
                                                                          "source": "gps"}


def _hog_alive(pid: int) -> bool:
    try:
        return "time.monotonic()" in Path(f"/proc/{pid}/cmdline").read_text()  # a reused pid is someone else
    except OSError:
        return False


@pytest.mark.timeout(80)
def test_real_short_run_under_load_through_the_cli(tmp_path, capsys):
    from deploy.cli.skyservo import main
    out = tmp_path / "lat"
    assert main(["latency", "--scene", str(SCENES / "empty.yaml"), "--duration", "8", "--perception", "oracle",
                 "--load", "1", "--out", str(out)]) == 0
    rep = json.loads((out / "latency.json").read_text())
    for k in ("end_to_end", "stages", "dropped", "cpu_cores", "rss_mb", "rate_hz", "load", "result", "held_speed",
              "command", "load_average"):
        assert k in rep, k
    assert set(rep["stages"]) == {"flow", "mask", "command", "setpoint", "applied", "perception", "control",
                                  "vehicle_io", "sim_apply"}
    assert set(rep["end_to_end"]) == {"p50_ms", "p95_ms", "p99_ms", "max_ms", "n"}
    procs = {"router", "sim_bridge", "perception", "control", "vehicle_io"}
    own = lambda d: {k for k in d if ".child" not in k}  # noqa: E731  (the sim's render process is a child)
    assert own(rep["cpu_cores"]) == procs | {"total"} and own(rep["rss_mb"]) == procs
    assert any(k.startswith("sim_bridge.child") and v > 0.05 for k, v in rep["cpu_cores"].items())
    assert all(v > 0 for v in rep["rss_mb"].values())
    assert rep["rate_hz"] == 20.0 and rep["load"] == 1 and "--load 1" in rep["command"]
    assert rep["partial"] and 7.5 < rep["flight_wall_s"] < 12  # the empty scene takes ~20 s: --duration cut it
    assert (out / "latency.png").stat().st_size > 10_000
    assert "end_to_end" in capsys.readouterr().out
    (pid,) = rep["load_pids"]
    assert rep["load_cpu_cores"]["hog0"] > 0.1  # it did compete
    assert not _hog_alive(pid)
    # needs the lead's Counters.trace calls in all four services (stages camera..applied)
    silent = [s for s, n in rep["trace_events"].items() if n == 0]
    if silent:
        pytest.xfail(f"no trace events yet from {silent}: the services' trace calls have not landed")
    assert rep["end_to_end"]["n"] > 0 and rep["end_to_end"]["p50_ms"] > 0
    assert rep["held_speed"]["median_mps"] > 0.5
