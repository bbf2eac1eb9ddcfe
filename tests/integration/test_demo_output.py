"""`skyservo demo` as the README describes it: a lockstep flight of the four processes to the goal, a
progress bar, one summary line, result.json with every service's counters, the recorder's table in its log."""
import json
import subprocess
import sys


def test_the_demo_prints_one_summary_line_and_logs_the_recording(tmp_path):
    out = tmp_path / "demo"
    p = subprocess.run([sys.executable, "-m", "deploy.cli", "demo", "--scene", "scenes/empty.yaml", "--out", str(out)],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.splitlines() == [p.stdout.strip()] and p.stdout.startswith("empty: success=True")
    assert "sim s |" in p.stderr  # the progress bar
    table = (out / "logs" / "recorder.log").read_text()
    assert "flight.mcap" in table and "sensors/camera/image" in table
    assert "not recorded" not in table and "note:" not in table  # the scene was given: nothing asked, nothing lost
    result = json.loads((out / "result.json").read_text())
    assert result["success"] and not result["collided"] and result["missed_setpoints"] == 0
    control = result["services"]["control"]
    assert set(result["services"]) == {"sim_bridge", "perception", "control", "vehicle_io"}
    assert abs(control["counters"]["received.mask"] - result["steps"] // 2) <= 1  # a mask per frame
    assert sum(t["n"] for k, t in control["timings"].items() if k.startswith("policy.")) == \
        control["counters"]["received.mask"]  # and an answer to each
    assert (out / "trajectory.csv").read_text().startswith("t,x,y,z,yaw,roll,pitch,airspeed\n")
