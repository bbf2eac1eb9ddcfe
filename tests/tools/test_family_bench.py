"""The family table's arithmetic (the flights: python -m deploy.bench.families)."""
from deploy.bench.families import flown, markdown, table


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
