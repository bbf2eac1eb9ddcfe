"""Control's inputs: messages turned into the Observation a law sees."""
import numpy as np
import pytest

from common.messages import FlowField, Header
from services.control.inputs import flow_factor, flow_per_period


def test_flow_factor_accepts_whole_decimations_only():
    assert flow_factor((240, 320), (240, 320)) == 1
    assert flow_factor((120, 160), (240, 320)) == 2
    assert flow_factor((60, 80), (240, 320)) == 4
    assert flow_factor((120, 100), (240, 320)) is None  # not the camera's aspect
    assert flow_factor((100, 160), (240, 320)) is None
    assert flow_factor((480, 640), (240, 320)) is None  # larger than the camera
    assert flow_factor((0, 0), (240, 320)) is None


def _flow(data, dt_s=0.05, prev_seq=3, stamp_ns=10**9):
    return FlowField(header=Header("v", 4, stamp_ns, "camera"), data=data.astype(np.float16), prev_seq=prev_seq,
                     dt_s=dt_s)


def test_a_decimated_field_is_repeated_over_its_blocks_and_rescaled_to_the_period():
    small = np.random.default_rng(0).normal(0, 1, (3, 4, 2)).astype(np.float16)
    out, _ = flow_per_period(_flow(small, dt_s=0.05), [], 0.1, (6, 8))
    assert out.shape == (6, 8, 2)
    np.testing.assert_allclose(out[::2, ::2], 2 * small.astype(np.float32), rtol=1e-3)  # 0.05 s -> 0.1 s
    np.testing.assert_array_equal(out[1::2, 1::2], out[::2, ::2])


def test_yaw_rate_is_the_mean_over_the_flow_interval_and_a_first_frame_has_no_flow():
    f = _flow(np.zeros((6, 8, 2)), dt_s=0.1, stamp_ns=10**9)
    rates = [(int(0.85e9), 9.0), (int(0.95e9), 0.2), (int(1.0e9), 0.4), (int(1.05e9), 9.0)]
    _, yaw = flow_per_period(f, rates, 0.1, (6, 8))
    assert yaw == pytest.approx(0.3)
    assert flow_per_period(_flow(np.zeros((6, 8, 2)), prev_seq=-1), rates, 0.1, (6, 8)) == (None, None)
