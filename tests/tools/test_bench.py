"""A two-scene bench smoke run through the whole stack: files and the results schema."""
import json
from pathlib import Path

from common import config
from deploy.bench.benchmark import RUN_KEYS, WIND_KEYS, run_bench
from sim_bridge.scene import scene_files

SCENES = Path(__file__).resolve().parents[2] / "scenes"


def test_bench_smoke(tmp_path):
    scenes = scene_files([str(SCENES / "empty.yaml"), str(SCENES / "head_on.yaml")])
    methods = ["fsvs", "radial_flow_balance"]
    run_bench(config.load(env={}), scenes, methods, "oracle", 2.0, 0, 2, tmp_path)
    res = json.loads((tmp_path / "results.json").read_text())
    assert set(res) == {"runs", "summary", "config"}
    assert len(res["runs"]) == 4 and all(set(r) == set(RUN_KEYS + WIND_KEYS) for r in res["runs"])
    assert {(r["scene"], r["method"]) for r in res["runs"]} == {(s, m) for s in ("empty", "head_on") for m in methods}
    for m in methods:
        s = res["summary"][m]
        assert set(s) == {"success", "total", "success_rate", "median_min_dist_m", "median_traj_length_m"}
        assert s["total"] == 2 and s["success"] == sum(r["success"] for r in res["runs"] if r["method"] == m)
        for scene in ("empty", "head_on"):
            run_dir = tmp_path / m / scene
            assert (run_dir / "trajectory.csv").read_text().startswith("t,x,y,z,yaw,roll,pitch,airspeed\n")
            assert json.loads((run_dir / "result.json").read_text())["scene"] == scene
    fsvs_head_on = next(r for r in res["runs"] if r["scene"] == "head_on" and r["method"] == "fsvs")
    assert fsvs_head_on["success"] and fsvs_head_on["min_dist_m"] > 3.0
    report = (tmp_path / "report.md").read_text()
    assert "## Success rate" in report and "| head_on |" in report
    assert (tmp_path / "plots" / "head_on.png").stat().st_size > 10_000
