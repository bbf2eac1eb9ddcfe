"""The family table's arithmetic and its conditions (the flights: python -m deploy.bench.families)."""
from deploy.bench.families_report import flown, markdown, table


def test_table_counts_success_and_clearance_per_family_and_combination():
    runs = [{"scene": "wall_2000_0", "method": "fsvs", "success": True, "min_dist_m": 4.0},
            {"scene": "wall_2000_1", "method": "fsvs", "success": False, "min_dist_m": 0.1},
            {"scene": "slot_2000_0", "method": "fsvs", "success": True, "min_dist_m": 2.0},
            {"scene": "slot_2000_0", "method": "rfb", "success": False, "min_dist_m": 1.0}]
    tab = table({"learned 2 m/s": {"runs": runs}, "oracle 2 m/s": {"runs": runs[:1]}}, "fsvs")
    assert tab["wall"]["learned 2 m/s"] == [1, 2, [4.0]] and tab["slot"]["learned 2 m/s"] == [1, 1, [2.0]]
    assert tab["total"]["learned 2 m/s"][:2] == [2, 3] and tab["total"]["oracle 2 m/s"][:2] == [1, 1]
    md = markdown(tab, ["learned 2 m/s", "oracle 2 m/s"], "cmd")
    assert "| slot | 1/1 (2.0 m) | – |" in md and "| total | 2/3 (3.0 m) | 1/1 (4.0 m) |" in md


def test_flown_takes_medians_over_runs_and_the_narrowest_successful_pass():
    def run(ok, dist, med, p90, top):
        return {"scene": "wall_2000_0", "method": "fsvs", "success": ok, "min_dist_m": dist,
                "ground_speed_median_mps": med, "ground_speed_p90_mps": p90, "ground_speed_max_mps": top}
    runs = [run(True, 3.0, 3.5, 4.0, 4.4), run(True, 1.5, 3.9, 4.0, 4.2), run(False, 0.2, 1.0, 2.0, 5.0)]
    f = flown({"learned 4 m/s": {"runs": runs}}, "fsvs")["learned 4 m/s"]
    assert f == {"ground_speed_median_mps": 3.5, "ground_speed_p90_mps": 4.0, "ground_speed_max_mps": 5.0,
                 "narrowest_pass_m": 1.5}
    assert "| learned 4 m/s | 3.5 | 4.0 | 5.0 | 1.5 |" in markdown({"total": {}}, ["learned 4 m/s"], "c",
                                                                  {"learned 4 m/s": f})


def test_a_larger_n_flies_only_the_new_scenes_and_merges_them(tmp_path):
    from deploy.bench.families import merged, missing
    from sim_bridge.scenegen import generate, write
    files = write(generate(3, 2000, "wall"), tmp_path)
    old = {"runs": [{"scene": "wall_2000_0", "method": "fsvs", "success": True, "min_dist_m": 4.0,
                     "traj_length_m": 90.0},
                    {"scene": "wall_2000_0", "method": "rfb", "success": False, "min_dist_m": 0.1},
                    {"scene": "gone_1", "method": "fsvs", "success": False, "min_dist_m": 0.1}],
           "config": {"part": 0}}
    assert [p.stem for p in missing(old, files, "fsvs")] == ["wall_2000_1", "wall_2000_2"]
    assert [p.stem for p in missing(None, files, "fsvs")] == [p.stem for p in files]
    new = {"runs": [{"scene": f"wall_2000_{k}", "method": "fsvs", "success": k == 1, "min_dist_m": 2.0,
                     "traj_length_m": 100.0}
                    for k in (1, 2)], "config": {"part": 1}}
    doc = merged(old, new, files, "fsvs")
    assert [r["scene"] for r in doc["runs"]] == ["wall_2000_0", "wall_2000_1", "wall_2000_2"]
    assert doc["summary"]["fsvs"]["success"] == 2 and doc["summary"]["fsvs"]["total"] == 3
    assert doc["parts"] == [{"part": 0}, {"part": 1}] and not missing(doc, files, "fsvs")


def doc(runs, timing="lockstep", load=None):
    """A results.json as the bench writes it; load None: one written before --load existed."""
    cfg = {"timing": timing} | ({} if load is None else {"load": load})
    return {"runs": [{"method": "fsvs", "collided": False, "traj_length_m": 100.0, "ground_speed_median_mps": 2.0,
                      "ground_speed_p90_mps": 2.0, "ground_speed_max_mps": 2.5} | r for r in runs],
            "summary": {}, "config": cfg}


def test_worst_clearance_over_successes_and_all_runs_and_the_cells_that_break_the_target():
    from deploy.bench.families_report import closer_than_target, worst, worst_md
    runs = [{"scene": "wall_2000_0", "success": True, "min_dist_m": 4.0},
            {"scene": "wall_2000_1", "success": True, "min_dist_m": 0.6},
            {"scene": "slot_2000_0", "success": True, "min_dist_m": 1.2},
            {"scene": "slot_2000_1", "success": False, "min_dist_m": 0.3, "collided": True},
            {"scene": "grid_2000_0", "success": False, "min_dist_m": 0.9},
            {"scene": "grid_2000_1", "success": True, "min_dist_m": None}]  # no clearance measured: left out
    w = worst({"learned 4 m/s": doc(runs)}, "fsvs", 1.0)
    assert w["wall"]["learned 4 m/s"] == {"success_m": 0.6, "all_m": 0.6, "below_target": True}
    assert w["slot"]["learned 4 m/s"] == {"success_m": 1.2, "all_m": 0.3, "below_target": False}
    assert w["grid"]["learned 4 m/s"] == {"success_m": None, "all_m": 0.9, "below_target": False}  # no success
    assert w["total"]["learned 4 m/s"] == {"success_m": 0.6, "all_m": 0.3, "below_target": True}
    assert closer_than_target(w, ["learned 4 m/s"]) == [{"family": "wall", "combo": "learned 4 m/s",
                                                         "clearance_m": 0.6}]
    assert worst({"learned 4 m/s": doc(runs)}, "fsvs", 0.5)["wall"]["learned 4 m/s"]["below_target"] is False
    md = "\n".join(worst_md(w, ["learned 4 m/s"], 1.0))
    assert "| wall | **0.6** / 0.6 |" in md and "| slot | 1.2 / 0.3 |" in md and "| grid | – / 0.9 |" in md
    assert "Successes closer than 1 m: wall at learned 4 m/s (0.60 m)" in md


def test_against_lockstep_flags_more_than_one_scene_fewer_per_family_and_any_collision():
    from deploy.bench.families_report import against_lockstep, compared_md
    def runs(ok):  # {scene: success}
        return [{"scene": s, "success": v, "min_dist_m": 2.0 if v else 0.3, "collided": v is None}
                for s, v in ok.items()]
    lock = {"wall_2000_0": True, "wall_2000_1": True, "wall_2000_2": True, "slot_2000_0": True,
            "slot_2000_1": True, "grid_2000_0": True}
    rt = {"wall_2000_0": False, "wall_2000_1": False, "wall_2000_2": True,  # 2 fewer: flagged
          "slot_2000_0": False, "slot_2000_1": True,  # 1 fewer: within the allowance
          "grid_2000_0": None,  # a collision
          "thin_towers_2000_0": True}  # lockstep never flew it: not compared
    results = {"learned 4 m/s": doc(runs(lock)), "learned 4 m/s realtime load 2": doc(runs(rt), "realtime", 2)}
    c = against_lockstep(results, "fsvs", list(results))
    assert list(c) == ["learned 4 m/s realtime load 2"] and c["learned 4 m/s realtime load 2"]["lockstep"] == \
        "learned 4 m/s"
    fam = c["learned 4 m/s realtime load 2"]["families"]
    assert fam["wall"] == {"scenes": 3, "success": 1, "lockstep_success": 3, "collisions": 0, "fewer": True,
                           "collided": False}
    assert not fam["slot"]["fewer"] and not fam["slot"]["collided"]
    assert fam["grid"]["collided"] and fam["grid"]["collisions"] == 1 and "thin_towers" not in fam
    assert fam["total"]["scenes"] == 6 and not fam["total"]["fewer"]  # the allowance is per family
    md = "\n".join(compared_md(c))
    assert "| wall | 1/3 vs 3/3, **more than one scene fewer** |" in md
    assert "| grid | 0/1 vs 1/1, **1 collision** |" in md
    assert "no collision: no (grid at learned 4 m/s realtime load 2, wall at learned 4 m/s realtime load 2)" in md


def test_conditions_fly_into_their_own_folders_and_a_folder_of_another_is_refused(tmp_path, monkeypatch):
    """No flight: every folder is complete. Lockstep results of before (no load recorded) are read as they
    were; a real-time run under load goes to its own folder and is tabled beside them."""
    import json

    import pytest

    from deploy.args import UsageError
    from deploy.bench import families, harness
    monkeypatch.setattr(families, "run_bench", lambda *a, **kw: pytest.fail("flew a scene already flown"))
    lock = [{"scene": "wall_2000_0", "success": True, "min_dist_m": 3.0},
            {"scene": "wall_2000_1", "success": True, "min_dist_m": 2.0}]
    rt = [{"scene": "wall_2000_0", "success": True, "min_dist_m": 0.8},
          {"scene": "wall_2000_1", "success": False, "min_dist_m": 0.3, "collided": True}]
    for name, d in (("learned_2", doc(lock)), ("learned_2_realtime_load2", doc(rt, "realtime", 2))):
        (tmp_path / name).mkdir()
        (tmp_path / name / "results.json").write_text(json.dumps(d))
    common = {"families": "wall", "n": 2, "masks": "learned", "speeds": "2", "out": str(tmp_path),
              "report": str(tmp_path / "report")}
    kinematic = ("sim.vehicle_model=kinematic",)  # folders from before the airframe, the default since
    old = families.run(**common, config=harness.ConfigOptions(set=kinematic))
    assert list(old["worst_clearance"]["wall"]) == ["learned 2 m/s"] and old["against_lockstep"] == {}
    md = (tmp_path / "report" / "families.md").read_text()
    assert "| wall | 2/2 (2.5 m) |" in md and "Successes closer than 1 m: none" in md
    rep = families.run(**common, load=2, config=harness.ConfigOptions(timing="realtime", set=kinematic))
    assert rep["folders"] == {"learned 2 m/s": str(tmp_path / "learned_2"),
                              "learned 2 m/s realtime load 2": str(tmp_path / "learned_2_realtime_load2")}
    assert rep["table"]["wall"] == {"learned 2 m/s": [2, 2, [3.0, 2.0]], "learned 2 m/s realtime load 2": [1, 2, [0.8]]}
    assert rep["closer_than_target"] == [{"family": "wall", "combo": "learned 2 m/s realtime load 2",
                                          "clearance_m": 0.8}]
    assert rep["against_lockstep"]["learned 2 m/s realtime load 2"]["families"]["wall"]["collided"]
    assert (tmp_path / "report" / "families.png").stat().st_size > 10_000
    with pytest.raises(UsageError, match="flown in realtime with load 2 in world kinematic, not realtime with load 0 "
                                         "in world kinematic"):
        (tmp_path / "learned_2_realtime").mkdir()
        (tmp_path / "learned_2_realtime" / "results.json").write_text(json.dumps(doc(rt, "realtime", 2)))
        families.run(**common, config=harness.ConfigOptions(timing="realtime", set=kinematic))


def test_the_merge_of_a_resumed_condition_keeps_its_timing_and_load(tmp_path):
    from deploy.bench.families import condition_of, merged
    from sim_bridge.scenegen import generate, write
    files = write(generate(2, 2000, "wall"), tmp_path)
    old = doc([{"scene": "wall_2000_0", "success": True, "min_dist_m": 2.0}], "realtime", 2)
    new = doc([{"scene": "wall_2000_1", "success": True, "min_dist_m": 2.0}], "realtime", 2)
    assert condition_of(merged(old, new, files, "fsvs")) == ("realtime", 2, "kinematic")
    # a results.json from before --load, and from before the airframe: the kinematic world
    assert condition_of(doc([], "lockstep")) == ("lockstep", 0, "kinematic")
    harsh = doc([], "lockstep")
    harsh["config"]["world"] = "harsh"
    assert condition_of(harsh) == ("lockstep", 0, "harsh")


def test_runs_that_missed_say_how_and_what_wind_and_a_headwind_past_the_airframe_stands_apart(tmp_path):
    """The issue's rule: a cell that misses says why; a headwind beyond the tilt limit is physics."""
    import json

    from deploy.bench.families import with_wind
    from deploy.bench.families_report import missed, missed_md
    runs = [{"scene": "wall_2000_0", "method": "fsvs", "success": True, "collided": False, "timeout": False,
             "min_dist_m": 3.0, "sim_time_s": 50.0, "headwind_mps": 2.0, "crosswind_mps": 1.0},
            {"scene": "wall_2000_1", "method": "fsvs", "success": False, "collided": False, "timeout": True,
             "min_dist_m": 2.5, "sim_time_s": 185.0, "headwind_mps": 15.0, "crosswind_mps": 0.0},
            {"scene": "slot_2000_0", "method": "fsvs", "success": False, "collided": True, "timeout": False,
             "min_dist_m": 0.2, "sim_time_s": 30.0, "headwind_mps": -3.0, "crosswind_mps": 4.0}]
    rows = missed({"learned 4 m/s gusty": {"runs": runs}}, "fsvs", ["learned 4 m/s gusty"],
                  {"learned 4 m/s gusty": 4.0}, top_airspeed=18.0)
    assert [(r["scene"], r["how"], r["beyond_airframe"]) for r in rows] == [
        ("wall_2000_1", "time limit", True), ("slot_2000_0", "contact", False)]
    md = "\n".join(missed_md(rows))
    assert md.index("slot_2000_0") < md.index("wall_2000_1")  # the loop's misses first, physics apart after
    assert "| learned 4 m/s gusty | wall_2000_1 | time limit **beyond the airframe** | 2.5 | 185.0 | 15.0 | 0.0 |" in md
    assert missed_md([]) == ["", "Runs that missed: none"]
    # a results.json from before the wind keys: the wind comes from the run's own result.json
    run = tmp_path / "part_1" / "fsvs" / "wall_2000_1"
    run.mkdir(parents=True)
    (run / "result.json").write_text(json.dumps({"world": {"headwind_mps": 5.5, "crosswind_mps": -1.0}}))
    old = {k: v for k, v in runs[1].items() if k not in ("headwind_mps", "crosswind_mps")}
    assert with_wind(old, tmp_path)["headwind_mps"] == 5.5 and with_wind(runs[1], tmp_path) is runs[1]
    assert "headwind_mps" not in with_wind(old | {"scene": "elsewhere"}, tmp_path)
