"""Identity of the learned mask from frame to frame (services/perception/track.py)."""
import numpy as np

from services.perception.track import MaskTracker


def square(left, top=20, side=20, h=60, w=80):
    m = np.zeros((h, w), np.float16)
    m[top:top + side, left:left + side] = 0.9
    return m


def shift_flow(dx, h=60, w=80):
    f = np.zeros((h, w, 2), np.float32)
    f[..., 0] = dx
    return f


def test_a_building_moving_across_the_image_keeps_its_id_because_the_flow_carries_it():
    t = MaskTracker()
    ids = [t.update(square(5), None)] + [t.update(square(5 + 15 * k), shift_flow(15)) for k in range(1, 4)]
    assert ids == [0, 0, 0, 0]
    # it moves on, at the same speed, and a different building appears: that one is new
    assert t.update(square(50, top=0, side=10), shift_flow(15)) == 0
    assert t.update(square(50, top=0, side=10), shift_flow(0)) == 1

def test_one_flickering_frame_does_not_start_a_track_but_a_new_building_that_stays_does():
    t = MaskTracker()
    still = shift_flow(0)
    assert [t.update(square(5), None), t.update(square(5), still)] == [0, 0]
    assert t.update(square(55), still) == 0  # one odd frame
    assert t.update(square(5), still) == 0  # and back
    assert t.update(square(55), still) == 0
    assert t.update(square(55), still) == 1  # two in a row that agree: another building
    assert t.update(square(55), still) == 1


def test_empty_frames_keep_the_id_and_two_disagreeing_misses_do_not_switch():
    t = MaskTracker()
    still = shift_flow(0)
    t.update(square(5), None)
    assert t.update(np.zeros((60, 80), np.float16), still) == 0
    assert t.update(square(5), still) == 0
    assert t.update(square(55), still) == 0
    assert t.update(square(30, top=0), still) == 0  # a miss, but not the same one as before
    t.reset()
    assert t.update(np.zeros((60, 80), np.float16), None) is None


def test_the_track_is_carried_by_the_flow_through_frames_without_a_mask():
    t = MaskTracker()
    empty = np.zeros((60, 80), np.float16)
    assert t.update(square(5), None) == 0
    for _ in range(3):  # the network loses the facade for three frames while it slides on
        assert t.update(empty, shift_flow(6)) == 0
    # it is back 24 px on, where the flow put it: the same building, not a new one
    assert [t.update(square(5 + 6 * k), shift_flow(6)) for k in (4, 5, 6)] == [0, 0, 0]


def test_a_facade_back_where_it_was_after_frames_without_a_mask_keeps_its_id():
    t = MaskTracker()
    empty = np.zeros((60, 80), np.float16)
    assert t.update(square(50), None) == 0
    # the vehicle yaws away (the flow carries the reference out of the image, where it is lost) and back
    for dx in (15, 15, -15, -15):
        assert t.update(empty, shift_flow(dx)) == 0
    assert [t.update(square(50), shift_flow(0)) for _ in range(3)] == [0, 0, 0]
