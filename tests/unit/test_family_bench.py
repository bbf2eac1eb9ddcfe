"""The family table's arithmetic (the flights: python -m deploy.family_bench)."""
from deploy.family_bench import markdown, table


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
