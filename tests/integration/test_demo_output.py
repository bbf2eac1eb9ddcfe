"""`skyservo demo` as the README describes it: a progress bar, one summary line, the recorder's table in its log."""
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
