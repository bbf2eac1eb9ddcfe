"""tests/unit/<package>: one process, no router, fast. tests/integration: the product in real processes,
Zenoh, pybullet flights. tests/tools: the bench, the measurement tools and training. tests/safety: never
in a wall, real time beside a CPU load (`make safety-test`). The marker follows the folder (`pytest -m
unit`), and a run of several takes the unit tests first."""
import pathlib

import pytest

from tests.helpers import Tap

HERE = pathlib.Path(__file__).resolve().parent
KINDS = ("unit", "integration", "tools", "safety")


def _kind(item) -> str | None:
    try:
        return pathlib.Path(item.fspath).resolve().relative_to(HERE).parts[0]
    except ValueError:
        return None


def pytest_collection_modifyitems(config, items):
    for item in items:
        if (kind := _kind(item)) in KINDS:
            item.add_marker(getattr(pytest.mark, kind))
    items.sort(key=lambda item: _kind(item) != "unit")  # stable: the order within each kind stays


@pytest.fixture
def tap():
    return Tap
