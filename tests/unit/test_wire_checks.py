"""Inputs bounded on the wire, the pure checks: run names (no paths from a reset), stamps both ways."""
import os

import pytest

from common.clock import stamp_problem
from sim_bridge.episode import MAX_RUN_CHARS, run_folder, run_problem


@pytest.mark.parametrize("run", ["fsvs/head_on", "a", "job-1/x_y.z", "a/b/c", "..a", "a..b", "x" * MAX_RUN_CHARS])
def test_run_names_that_stay_under_the_out_folder(run, tmp_path):
    assert run_problem(run) is None
    assert run_folder(tmp_path, run) == (tmp_path / run).resolve()


@pytest.mark.parametrize("run", ["../../etc", "/tmp/x", "..", ".", "a/../b", "a/./b", "a//b", "a/", "/", "",
                                 "a b", "a\\b", "a\nb", "é", "C:x", "x" * (MAX_RUN_CHARS + 1), 5,
                                 ["a"]])
def test_run_names_refused(run, tmp_path):
    assert run_problem(run) is not None
    with pytest.raises(ValueError):
        run_folder(tmp_path, run)


def test_run_folder_without_a_name_or_an_out_folder(tmp_path):
    assert run_folder(tmp_path, None) == tmp_path
    assert run_folder(None, None) is None
    assert run_folder(None, "fsvs/head_on") is None  # a valid name, and nothing is written
    with pytest.raises(ValueError):
        run_folder(None, "../x")  # refused even when nothing would be written


def test_a_symbolic_link_out_of_the_out_folder_is_refused(tmp_path):
    out, outside = tmp_path / "out", tmp_path / "outside"
    out.mkdir()
    outside.mkdir()
    os.symlink(outside, out / "link")
    assert run_problem("link/x") is None  # the name is fine: where it resolves is not
    with pytest.raises(ValueError, match="outside the out folder"):
        run_folder(out, "link/x")


def test_stamps_judged_both_ways():
    s = 1_000_000_000
    assert stamp_problem(10 * s, 10 * s, 0.5, 0.5) is None
    assert stamp_problem(10 * s - s // 2, 10 * s, 0.5, 0.5) is None  # at the limits: still fine
    assert stamp_problem(10 * s + s // 2, 10 * s, 0.5, 0.5) is None
    old = stamp_problem(8 * s, 10 * s, 0.5, 0.5)
    early = stamp_problem(13 * s, 10 * s, 0.5, 0.5)
    assert old[0] == "old" and "2.000 s ago" in old[1]
    assert early[0] == "early" and "3.000 s ahead" in early[1]
    assert stamp_problem(2**62, 10 * s, 0.5, 0.5)[0] == "early"  # far future: never "young enough"
    assert stamp_problem(-(2**62), 10 * s, 0.5, 0.5)[0] == "old"
