"""Control's inputs: messages turned into the Observation a law sees."""
import math

import numpy as np
import pytest

from common.messages import Attitude, FlowField, Header
from common.samples import History
from services.control.inputs import flow_factor, flow_per_period


def test_flow_factor_accepts_whole_decimations_only():
    assert flow_factor((240, 320), (240, 320)) == 1
    assert flow_factor((120, 160), (240, 320)) == 2
    assert flow_factor((60, 80), (240, 320)) == 4
    assert flow_factor((120, 100), (240, 320)) is None  # not the camera's aspect
    assert flow_factor((100, 160), (240, 320)) is None
    assert flow_factor((480, 640), (240, 320)) is None  # larger than the camera
    assert flow_factor((0, 0), (240, 320)) is None


def _flow(data, dt_s=0.05, prev_seq=3, stamp_ns=10**9, exposure_ns=0):
    return FlowField(header=Header("v", 4, stamp_ns, "camera"), data=data.astype(np.float16), prev_seq=prev_seq,
                     dt_s=dt_s, exposure_ns=exposure_ns)


def _attitudes(*stamp_yaw_rate):
    h = History()
    for stamp, yaw, rate in stamp_yaw_rate:
        h.add(Attitude(header=Header("v", 0, stamp, "base_link"), yaw_enu_rad=yaw, yaw_rate_frd=rate))
    return h


def test_a_decimated_field_is_repeated_over_its_blocks_and_rescaled_to_the_period():
    small = np.random.default_rng(0).normal(0, 1, (3, 4, 2)).astype(np.float16)
    out, yaw = flow_per_period(_flow(small, dt_s=0.05), History(), 0.1, (6, 8))
    assert out.shape == (6, 8, 2) and yaw is None  # no attitude: no derotation known
    np.testing.assert_allclose(out[::2, ::2], 2 * small.astype(np.float32), rtol=1e-3)  # 0.05 s -> 0.1 s
    np.testing.assert_array_equal(out[1::2, 1::2], out[::2, ::2])


def test_the_yaw_rate_is_the_headings_change_between_the_flows_frames_and_a_first_frame_has_no_flow():
    """Not the body's yaw rates in between (here 9 rad/s, wildly off): the heading at each end. Turning
    right (FRD +) is ENU yaw going down; a turn across +-pi is one small turn."""
    f = _flow(np.zeros((6, 8, 2)), dt_s=0.1, stamp_ns=10**9)
    atts = _attitudes((int(0.9e9), 0.10, 9.0), (int(0.95e9), 0.0, 9.0), (int(1.0e9), 0.07, 9.0))
    _, yaw = flow_per_period(f, atts, 0.1, (6, 8))
    assert yaw == pytest.approx(0.3)
    across = _attitudes((int(0.9e9), -math.pi + 0.01, 0.0), (int(1.0e9), math.pi - 0.01, 0.0))
    assert flow_per_period(f, across, 0.1, (6, 8))[1] == pytest.approx(0.2)  # 0.02 rad left, not 6.26 right
    assert flow_per_period(_flow(np.zeros((6, 8, 2)), prev_seq=-1), atts, 0.1, (6, 8)) == (None, None)


def test_an_end_between_attitude_samples_is_carried_forward_by_its_rate():
    f = _flow(np.zeros((6, 8, 2)), dt_s=0.1, stamp_ns=10**9)
    atts = _attitudes((int(0.88e9), 0.0, 1.0), (int(0.98e9), -0.1, 1.0))  # 50 Hz-like, not on the frames
    _, yaw = flow_per_period(f, atts, 0.1, (6, 8))
    assert yaw == pytest.approx(1.0, rel=1e-6)  # -0.02 at 0.9 s, -0.12 at 1.0 s


def test_a_stamp_error_cancels_in_the_derotation():
    """The frames were 0.1 s apart but stamped 0.13 s: the flow holds a 0.05 rad turn, rescaled to the
    0.1 s period as 0.05 * 0.1 / 0.13; the rate times the period must take exactly that out."""
    f = _flow(np.zeros((6, 8, 2)), dt_s=0.13, stamp_ns=10**9)
    atts = _attitudes((10**9 - int(0.13e9), 0.05, 0.5), (10**9, 0.0, 0.5))
    _, yaw = flow_per_period(f, atts, 0.1, (6, 8))
    assert yaw * 0.1 == pytest.approx(0.05 * 0.1 / 0.13)


def test_the_rotation_is_taken_between_the_views_instants_not_when_the_frame_was_sent():
    """A frame sent 40 ms after it showed (the sim's render): the heading's change over the 0.1 s before
    it was sent is another turn in a gust (here 0.2 rad left) than the flow's own (0.1 rad right)."""
    f = _flow(np.zeros((6, 8, 2)), dt_s=0.1, stamp_ns=int(1.04e9), exposure_ns=10**9)
    atts = _attitudes((int(0.9e9), 0.1, 0.0), (int(0.94e9), 0.5, 0.0), (int(1.0e9), 0.0, 0.0),
                      (int(1.04e9), 0.7, 0.0))
    _, yaw = flow_per_period(f, atts, 0.1, (6, 8))
    assert yaw == pytest.approx(1.0)
    f.exposure_ns = 0  # a source that gives no exposure: the stamp is the view's instant
    assert flow_per_period(f, atts, 0.1, (6, 8))[1] == pytest.approx(-2.0)
