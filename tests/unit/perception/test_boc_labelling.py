"""The Building-of-Concern rule on hand-built scenes (camera at 10 m, heading +x unless said)."""
import math

import numpy as np

from services.perception.boc import boc_mask, building_of_concern, ray_box_distances

POS = np.array([0.0, 0.0, 10.0])


def box(cx, cy, sx=10.0, sy=10.0, h=60.0, yaw_deg=0.0):
    return [cx, cy, sx, sy, h, math.radians(yaw_deg)]


def test_head_on_building_is_the_boc_at_its_face_distance():
    idx, d = building_of_concern(POS, 0.0, np.array([box(50, 0)]))
    assert idx == 0 and abs(d - 45.0) < 1e-6


def test_nearer_of_two_in_line_wins_regardless_of_order():
    boxes = np.array([box(70, 0), box(30, 0)])
    assert building_of_concern(POS, 0.0, boxes)[0] == 1


def test_corridor_width_decides_a_side_building():
    # inner face at y = 3.5: inside the 4 m half-width corridor; at y = 4.5 it is outside
    assert building_of_concern(POS, 0.0, np.array([box(30, 8.5)]))[0] == 0
    assert building_of_concern(POS, 0.0, np.array([box(30, 9.5)]))[0] is None
    assert building_of_concern(POS, 0.0, np.array([box(30, 9.5)]), half_width=5.0)[0] == 0


def test_corridor_height_decides_a_low_building():
    assert building_of_concern(POS, 0.0, np.array([box(30, 0, h=6.5)]))[0] is None  # below 10 - 3
    assert building_of_concern(POS, 0.0, np.array([box(30, 0, h=7.5)]))[0] == 0


def test_behind_and_beyond_range_are_not_concerns():
    assert building_of_concern(POS, 0.0, np.array([box(-30, 0)]))[0] is None
    assert building_of_concern(POS, 0.0, np.array([box(100, 0)]), max_range=80.0)[0] is None
    assert building_of_concern(POS, 0.0, np.zeros((0, 6))) == (None, None)


def test_heading_and_rotated_boxes():
    # heading north (+y): a building east is not in the way, one north is
    boxes = np.array([box(40, 0), box(0, 40)])
    assert building_of_concern(POS, math.pi / 2, boxes)[0] == 1
    # a 4 m thick slab rotated 45 deg, centre (30, 12) off the line, still blocks it; the corridor's
    # left edge (y = +4) meets its near face first, at x = 30 - 8 + 16 - 2 sqrt(2)
    slab = np.array([box(30, 12, sx=4.0, sy=40.0, yaw_deg=45.0)])
    idx, d = building_of_concern(POS, 0.0, slab)
    assert idx == 0 and abs(d - (38.0 - 2 * math.sqrt(2))) < 1e-6


def test_ray_inside_a_box_enters_at_zero():
    d = ray_box_distances(np.array([[0.0, 0.0, 5.0]]), np.array([1.0, 0.0, 0.0]), np.array([box(0, 0)]))
    assert d[0, 0] == 0.0


def test_mask_selects_only_the_boc_label():
    labels = np.array([[0, 1, 2], [2, 2, 1]], np.uint16)
    assert (boc_mask(labels, 1) == np.array([[0, 0, 255], [255, 255, 0]])).all()
    assert boc_mask(labels, None).sum() == 0


def test_box_distance():
    from services.perception.boc import box_distance
    b = np.array(box(0, 0, sx=10, sy=4, h=20, yaw_deg=90))  # rotated: 4 m along x, 10 m along y
    assert abs(box_distance(np.array([5.0, 0.0, 10.0]), b) - 3.0) < 1e-9
    assert abs(box_distance(np.array([0.0, 8.0, 10.0]), b) - 3.0) < 1e-9
    assert box_distance(np.array([0.0, 0.0, 5.0]), b) == 0.0
    assert abs(box_distance(np.array([0.0, 0.0, 23.0]), b) - 3.0) < 1e-9


def _labels_with(idx_cols):
    lab = np.zeros((24, 32), np.uint16)
    for idx, cols in idx_cols.items():
        lab[:, cols] = idx + 1
    return lab


def test_oracle_keeps_the_engaged_building_until_it_leaves_view():
    from services.perception.masks import OracleMask
    boxes = np.array([box(30, 0, sx=10, sy=10), box(20, -12, sx=6, sy=6)])
    oracle = OracleMask(boxes, 4.0, 3.0, 80.0, hold_area=0.05)
    lab = _labels_with({0: slice(10, 30)})
    mask, d, track = oracle(None, POS, 0.0, lab)
    assert track == 0 and abs(d - 25.0) < 1e-9 and mask[:, 15].all()
    # sidestepped north: the corridor misses building 0, which is still in view -> still the BoC
    side = np.array([0.0, 10.0, 10.0])
    assert building_of_concern(side, 0.0, boxes)[0] is None
    mask, d, track = oracle(None, side, 0.0, _labels_with({0: slice(26, 32)}))
    assert track == 0 and mask[:, 28].all() and abs(d - math.hypot(25.0, 5.0)) < 1e-9  # to its corner
    # out of view (area below hold_area): released
    mask, d, track = oracle(None, side, 0.0, _labels_with({0: slice(31, 32)}))
    assert track is None and mask.sum() == 0


def test_oracle_switches_to_a_nearer_building_in_the_corridor():
    from services.perception.masks import OracleMask
    boxes = np.array([box(40, 0, sx=10, sy=10), box(20, -5, sx=4, sy=4)])
    oracle = OracleMask(boxes, 4.0, 3.0, 80.0, hold_area=0.05)
    # from y = 6 the corridor (y 2..10) meets building 0 only
    _, _, track = oracle(None, np.array([0.0, 6.0, 10.0]), 0.0, _labels_with({0: slice(10, 30)}))
    assert track == 0
    # from y = -3 the corridor meets building 1 first, nearer than the held one: it takes over
    mask, d, track = oracle(None, np.array([0.0, -3.0, 10.0]), 0.0, _labels_with({0: slice(20, 32), 1: slice(0, 8)}))
    assert track == 1 and mask[:, 4].all() and not mask[:, 25].any()


def test_oracle_masks_flanking_buildings_only_while_there_is_a_boc():
    from services.perception.masks import OracleMask
    # BoC 25 m ahead; building 1 alongside, 5 m off the path; building 2 far to the side
    boxes = np.array([box(30, 0, sx=10, sy=10), box(5, -8, sx=6, sy=6), box(10, -40, sx=6, sy=6)])
    lab = _labels_with({0: slice(10, 20), 1: slice(24, 32), 2: slice(0, 4)})
    plain = OracleMask(boxes, 4.0, 3.0, 80.0)(None, POS, 0.0, lab)[0]
    mask, d, track = OracleMask(boxes, 4.0, 3.0, 80.0, flank_m=8.0)(None, POS, 0.0, lab)
    assert track == 0 and abs(d - 25.0) < 1e-9  # the BoC and its distance are unchanged
    assert plain[:, 15].all() and not plain[:, 28].any()
    assert mask[:, 15].all() and mask[:, 28].all() and not mask[:, 2].any()  # the far one stays out
    # nothing ahead: a building alongside alone is not a concern
    away = OracleMask(boxes, 4.0, 3.0, 80.0, flank_m=8.0)(None, POS, math.pi / 2, lab)
    assert away[2] is None and away[0].sum() == 0


def test_oracle_publishes_the_depth_of_the_nearest_face_it_sees_not_the_corridor_edge():
    """Heading 30 deg past a tower's corner: the corridor's right edge meets the west face 8 m on,
    but the face the camera sees is nearer at the image edge. Control lays the mask's columns out
    at the published depth, so it must be the seen one (a level camera at 10 m, 90 deg wide)."""
    from common.camera import Intrinsics
    from services.perception.masks import OracleMask
    intr = Intrinsics.from_hfov(64, 48, 90.0)
    tower = np.array([box(35, 0, sx=12, sy=16)])  # west face x = 29, north face y = 8
    pos, yaw = np.array([20.0, 6.0, 10.0]), math.radians(30.0)
    tans = (np.arange(64) + 0.5 - intr.cx) / intr.fx
    bearing = yaw - np.arctan(tans)  # world bearing of each column (right of the nose is negative)
    hits_face = 6.0 + 9.0 * np.tan(bearing) <= 8.0
    labels = np.zeros((48, 64), np.int32)
    labels[:, hits_face] = 1
    truth_z = (9.0 / np.cos(bearing) * np.cos(np.arctan(tans)))[hits_face].min()
    _, corridor = building_of_concern(pos, yaw, tower)
    _, d, track = OracleMask(tower, 4.0, 3.0, 80.0, camera=intr)(None, pos, yaw, labels)
    assert track == 0 and abs(d - truth_z) < 0.05 and abs(corridor - d) > 1.0
    # head on, the face seen and the corridor agree
    head = np.zeros((48, 64), np.int32)
    head[:, 20:44] = 1
    _, d, _ = OracleMask(np.array([box(30, 0)]), 4.0, 3.0, 80.0, camera=intr)(None, POS, 0.0, head)
    assert abs(d - 25.0) < 1e-6
