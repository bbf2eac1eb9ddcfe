"""The BoC distance report's arithmetic (the flights themselves: python -m deploy.studies.boc_distance)."""
import pytest

from deploy.studies.boc_distance import summarise


def test_summary_counts_coverage_and_relative_errors_by_distance():
    pairs = [(10.0, 11.0, 1.0), (10.0, 8.0, 0.5), (20.0, 30.0, 6.0), (40.0, 40.0, 2.0), (40.0, None, None),
             (100.0, 50.0, 10.0)]
    s = summarise(pairs)
    assert s["frames"] == 6 and s["with_estimate"] == 5 and s["coverage"] == pytest.approx(5 / 6, abs=1e-3)
    assert s["median_rel_error"] == pytest.approx(0.2)  # of 0.1, 0.2, 0.5, 0.0, 0.5
    assert s["near"]["10m"] == {"median_rel_error": pytest.approx(0.15), "n": 2}
    assert s["near"]["20m"]["n"] == 1 and s["near"]["40m"]["median_rel_error"] == 0.0
    assert s["median_signed_rel_error"] == pytest.approx(0.0)  # of +0.1, -0.2, +0.5, 0.0, -0.5
    assert s["within_2_sigma"] == pytest.approx(0.6)  # not 8 vs 10 +- 1, nor 50 vs 100 +- 20
    assert summarise([])["coverage"] is None
