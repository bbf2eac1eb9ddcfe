"""The bench groups its success table by suite: the public suite's prefixes, the generated families."""
import pytest

from deploy.bench.benchmark import suite_of
from sim_bridge.families import FAMILIES


@pytest.mark.parametrize("name, suite", [("campus_01", "campus"), ("urban_06", "urban"), ("head_on", "other"),
                                         ("behind_goal_2000_3", "behind_goal"), ("thin_towers_1000_0", "thin_towers"),
                                         ("gen_1_17", "generated"), ("wall_2000", "other"), ("foo_1_2", "other")])
def test_suite_of(name, suite):
    assert suite_of(name) == suite


def test_every_family_is_a_suite():
    assert all(suite_of(f"{f}_2000_0") == f for f in FAMILIES)
