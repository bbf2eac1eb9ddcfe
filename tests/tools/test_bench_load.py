"""`--load N`: the bench's busy processes run while it flies, are renewed when they end by themselves
(each is bounded in time), are killed when it ends, and the load is recorded in results.json."""
import json
import time

from common import config
from deploy.bench import benchmark


def test_load_renews_its_hogs_and_stops_them():
    load = benchmark.Load(2, seconds=0.3)
    try:
        first = list(load.hogs)
        assert len(first) == 2 and all(p.poll() is None for p in first)
        time.sleep(1.0)  # past their own bound: they have ended
        load.renew()
        assert all(p.poll() is not None for p in first) and load.started == 4
        assert all(p.poll() is None for p in load.hogs)
    finally:
        load.stop()
    assert all(p.poll() is not None for p in load.hogs)


def test_the_bench_records_its_load_and_leaves_no_hog_behind(tmp_path, monkeypatch):
    started = []

    def start_load(n, seconds):
        hogs = real(n, seconds)
        started.extend(hogs)
        return hogs
    real = benchmark.start_load
    monkeypatch.setattr(benchmark, "start_load", start_load)
    benchmark.run_bench(config.load(env={}), [], ["fsvs"], "oracle", 2.0, 0, 1, tmp_path, load=2)  # nothing to fly
    assert len(started) == 2 and all(p.poll() is not None for p in started)
    cfg = json.loads((tmp_path / "results.json").read_text())["config"]
    assert cfg["load"] == 2 and cfg["timing"] == "lockstep" and len(cfg["load_average_at_start"]) == 3
