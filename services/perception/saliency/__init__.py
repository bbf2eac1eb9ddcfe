"""Learned Building-of-Concern saliency: a scaled-down BASNet that predicts the mask from one RGB frame.

OpenMP threads that spin while they wait (libgomp's default) fight every other process for
the cores: on a loaded 2-core machine, torch with 2 spinning threads ran a training epoch 17x
slower than with 1 (74 s vs 4.3 s) and inference up to 100x; with passive waiting 2 threads
cost 1.2-1.7x of 1 thread's time under load instead. The setting is read once, when torch is
first imported, so it is set here when this package comes first, and `check_threads` warns
when it came too late.
"""
import os
import sys
import warnings

_set_by_caller = "OMP_WAIT_POLICY" in os.environ  # then it was there when torch started, whenever that was
_in_time = "torch" not in sys.modules
if _in_time:
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
PASSIVE_WAIT = os.environ.get("OMP_WAIT_POLICY", "").upper() == "PASSIVE" and (_set_by_caller or _in_time)


def check_threads(threads: int) -> None:
    """Warn when more than one torch thread would spin-wait (see the module docstring)."""
    if threads > 1 and not PASSIVE_WAIT:
        warnings.warn(f"{threads} torch threads with spinning OpenMP waits can run many times slower on shared "
                      "cores: set OMP_WAIT_POLICY=PASSIVE before torch is imported", RuntimeWarning, stacklevel=3)
