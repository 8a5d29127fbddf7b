"""The edge pinch's geometry (skills/edge_pinch.py) on synthetic clouds, without the simulator."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sapien

from plugins.rotations import matrix_to_quat
from skills import edge_pinch
from skills.approach import top_down
from worlds.fetch import FINGER_TIP


def _book(cx: float, cy: float, length: float, width: float, bottom: float = 0.8, thick: float = 0.035,
          yaw: float = 0.0) -> np.ndarray:
    """Top-face points of a box `length` along `yaw` by `width`, like a camera above it sees."""
    u, v = np.meshgrid(np.linspace(-length / 2, length / 2, 40), np.linspace(-width / 2, width / 2, 30))
    c, s = math.cos(yaw), math.sin(yaw)
    x, y = cx + u * c - v * s, cy + u * s + v * c
    return np.stack([x.ravel(), y.ravel(), np.full(x.size, bottom + thick)], axis=1)


FOOTPRINT = (0.0, 0.0, 1.2, 0.8)  # a table from x 0 to 1.2, y 0 to 0.8


def test_the_edge_facing_the_robot():
    n, e = edge_pinch.facing_edge(FOOTPRINT, (0.6, -0.4))  # the robot south of the table
    assert np.allclose(n, [0.0, -1.0]) and e == pytest.approx(0.0)
    n, e = edge_pinch.facing_edge(FOOTPRINT, (1.6, 0.3))  # east of it
    assert np.allclose(n, [1.0, 0.0]) and e == pytest.approx(1.2)


def test_a_book_is_dragged_until_its_near_part_overhangs_and_its_centre_stays_on():
    cloud = _book(0.6, 0.3, 0.23, 0.16, yaw=math.pi / 2)  # 23 cm across the edge, its near side 18.5 cm in
    n, e = edge_pinch.facing_edge(FOOTPRINT, (0.6, -0.4))
    slide = edge_pinch.plan_slide(cloud, 0.835, n, e)
    assert not isinstance(slide, str)
    assert slide.overhang == pytest.approx(edge_pinch.OVERHANG)
    assert slide.distance == pytest.approx(0.185 + edge_pinch.OVERHANG, abs=0.002)
    assert slide.press[:2] == pytest.approx([0.6, 0.3], abs=0.002) and slide.press[2] < 0.835
    # its centre after the drag is still over the top by more than COM_MARGIN
    assert 0.3 - slide.distance > e + edge_pinch.COM_MARGIN - 0.001
    # a book already overhanging is not dragged
    over = _book(0.6, 0.115 - 0.06, 0.23, 0.16, yaw=math.pi / 2)
    assert edge_pinch.plan_slide(over, 0.835, n, e).distance == pytest.approx(0.0, abs=0.002)


def test_an_object_too_short_across_the_edge_is_not_dragged():
    # 8 cm across the edge: its centre would leave the top before the pinch had room under it
    assert isinstance(edge_pinch.plan_slide(_book(0.6, 0.3, 0.3, 0.08), 0.835, np.array([0.0, -1.0]), 0.0), str)


def test_pinches_close_vertically_on_the_overhang_clear_of_the_edge():
    n, e = np.array([0.0, -1.0]), 0.0
    cloud = _book(0.6, 0.115 - 0.06, 0.23, 0.16, yaw=math.pi / 2)  # near edge 6 cm past the edge
    cands = edge_pinch.pinch_candidates(cloud, 0.835, 0.8, n, e)
    assert cands and len(cands) % 2 == 0
    first = cands[0].pose.to_transformation_matrix()
    assert np.allclose(first[:3, 0], [0.0, 1.0, 0.0], atol=1e-6)  # pointing in, square to the edge
    assert abs(first[2, 1]) == pytest.approx(1.0)  # closing vertically
    assert cands[0].pose.p[2] == pytest.approx(0.8175)  # at mid-thickness
    tip = cands[0].pose.p[:2] + first[:2, 0] * FINGER_TIP
    assert tip[1] == pytest.approx(-0.06 + edge_pinch.PINCH_DEEP, abs=0.002)  # as deep as the overhang allows
    for c in cands:
        m = c.pose.to_transformation_matrix()
        assert float((c.pose.p[:2] + m[:2, 0] * FINGER_TIP) @ n) >= e + edge_pinch.EDGE_CLEAR - 1e-9
    # overhanging less, pinched less deep
    short = _book(0.6, 0.115 - 0.045, 0.23, 0.16, yaw=math.pi / 2)
    c = edge_pinch.pinch_candidates(short, 0.835, 0.8, n, e)[0]
    tip = c.pose.p[:2] + c.pose.to_transformation_matrix()[:2, 0] * FINGER_TIP
    assert tip[1] == pytest.approx(-edge_pinch.EDGE_CLEAR, abs=0.002)
    # not overhanging: no pinch would keep the lower finger off the edge
    assert edge_pinch.pinch_candidates(_book(0.6, 0.2, 0.23, 0.16, yaw=math.pi / 2), 0.835, 0.8, n, e) == []


def test_the_held_edge_and_the_put_down_over_the_receptacles_edge():
    n, e = np.array([0.0, -1.0]), 0.0
    cloud = _book(0.6, 0.115 - 0.06, 0.23, 0.16, yaw=math.pi / 2)
    cand = edge_pinch.pinch_candidates(cloud, 0.835, 0.8, n, e)[0]
    held = edge_pinch.held_edge(cand.pose, cloud, 0.835, 0.8)
    assert held["edge"] and held["up"] in (True, False)
    assert held["depth"] == pytest.approx(0.23, abs=0.02) and held["span"] == pytest.approx(0.16, abs=0.02)
    assert held["below_tcp"] == pytest.approx(0.0175)
    assert held["edge_in"] == pytest.approx(FINGER_TIP - edge_pinch.PINCH_DEEP, abs=0.003)
    # on another table (y from 2 to 3, the robot south of it)
    n2, e2 = edge_pinch.facing_edge((0.0, 2.0, 1.0, 3.0), (0.5, 1.5))
    table = (0.0, 2.0, 0.85, 3.0)
    poses = edge_pinch.put_down_poses(held, n2, e2, np.array([0.5, 1.6]), 0.7, lambda *a: True, table)
    # along the edge from in front of the shoulder both ways, brought onto the table where one would reach past
    # its end (0.3 m east the book's 16 cm would): the last one as far east as the book stays ON_TOP inside
    xs = [float(c[0]) for _, c in poses]
    assert xs[:3] == pytest.approx([0.5, 0.45, 0.55], abs=1e-6) and len(xs) == len(edge_pinch.PUT_ALONG)
    assert max(xs) == pytest.approx(0.85 - edge_pinch.ON_TOP - held["span"] / 2, abs=1e-6)
    assert min(abs(a - b) for i, a in enumerate(xs) for b in xs[i + 1:]) >= 0.02
    release, centre = poses[0]
    assert release.p[2] == pytest.approx(0.7 + held["below_tcp"] + 0.01)
    # the object's near edge PUT_OVER past the table's edge, its centre over the top
    near = release.p[1] + held["edge_in"]
    assert near == pytest.approx(2.0 - edge_pinch.PUT_OVER, abs=1e-6)
    assert centre[1] == pytest.approx(near + held["depth"] / 2, abs=1e-6) and centre[1] > 2.0 + 0.03
    assert release.p[0] == pytest.approx(0.5 - held["across_mid"], abs=1e-6)
    # where something stands on the top, that stretch is left out
    busy = np.array([[0.5, 2.1, 0.75]] * 10)
    free = [c for _, c in edge_pinch.put_down_poses(
        held, n2, e2, np.array([0.5, 1.6]), 0.7,
        lambda c, d, s, y: edge_pinch.footprint_free(busy, 0.7, c, d, s, y), table)]
    assert free and all(abs(c[0] - 0.5) > held["span"] / 2 for c in free)
    # a narrow top: only where the whole book is on it
    narrow = edge_pinch.put_down_poses(held, n2, e2, np.array([0.5, 1.6]), 0.7, lambda *a: True,
                                       (0.35, 2.0, 0.65, 3.0))
    xs = [float(c[0]) for _, c in narrow]
    assert xs[0] == pytest.approx(0.5) and len(xs) == 3
    assert all(0.35 + edge_pinch.ON_TOP - 1e-9 <= x - held["span"] / 2 and x + held["span"] / 2
               <= 0.65 - edge_pinch.ON_TOP + 1e-9 for x in xs)
    # something thin just inside the far part of the stretch in front: the book goes further out over the edge
    thin = np.array([[0.5, 2.0 - edge_pinch.PUT_OVER + held["depth"] + 0.01, 0.72]] * 10)
    out = edge_pinch.put_down_poses(held, n2, e2, np.array([0.5, 1.6]), 0.7,
                                    lambda c, d, s, y: edge_pinch.footprint_free(thin, 0.7, c, d, s, y), table)
    release, centre = out[0]
    assert centre[0] == pytest.approx(0.5, abs=1e-6)
    assert release.p[1] + held["edge_in"] == pytest.approx(2.0 - edge_pinch.PUT_OVER_MORE, abs=1e-6)


def test_a_book_goes_down_closer_to_its_neighbours_only_where_no_stretch_has_the_usual_room():
    """Two objects on the top 1.2 cm beyond the book's sides where it would go in front of the shoulder: not
    PUT_CLEAR free, so at first the book goes further along the edge; where the top is so narrow that it is the
    only stretch, it goes down between them with PUT_CLEAR_TIGHT; 3 mm beyond its sides, not at all."""
    cloud = _book(0.6, 0.115 - 0.06, 0.23, 0.16, yaw=math.pi / 2)
    n, e = np.array([0.0, -1.0]), 0.0
    held = edge_pinch.held_edge(edge_pinch.pinch_candidates(cloud, 0.835, 0.8, n, e)[0].pose, cloud, 0.835, 0.8)
    n2, e2 = edge_pinch.facing_edge((0.0, 2.0, 1.0, 3.0), (0.5, 1.6))

    def neighbours(gap: float) -> np.ndarray:
        return np.array([[0.5 + side * (held["span"] / 2 + gap), 2.1, 0.75] for side in (-1, 1)] * 10)

    wide = (0.0, 2.0, 1.0, 3.0)
    poses, clear = edge_pinch.free_put_down_poses(held, n2, e2, np.array([0.5, 1.6]), 0.7, neighbours(0.012), wide)
    assert clear == edge_pinch.PUT_CLEAR and all(abs(float(c[0]) - 0.5) > 0.05 for _, c in poses)
    narrow = (0.5 - held["span"] / 2 - edge_pinch.ON_TOP - 0.005, 2.0, 0.5 + held["span"] / 2 + edge_pinch.ON_TOP
              + 0.005, 3.0)
    poses, clear = edge_pinch.free_put_down_poses(held, n2, e2, np.array([0.5, 1.6]), 0.7, neighbours(0.012), narrow)
    assert clear == edge_pinch.PUT_CLEAR_TIGHT and poses
    assert all(float(c[0]) == pytest.approx(0.5, abs=0.006) for _, c in poses)
    assert edge_pinch.free_put_down_poses(held, n2, e2, np.array([0.5, 1.6]), 0.7, neighbours(0.003), narrow)[0] == []


def test_a_book_pinched_skewed_needs_only_its_own_rectangle_free_on_the_receptacle():
    """A book lying 29 degrees off square to the table's edge is pinched skewed (square to the edge): put down,
    it covers its own 23 x 16 cm rectangle, not the larger box along the hand around it, and something standing
    in a corner of that box leaves the stretch free."""
    n, e = np.array([0.0, -1.0]), 0.0
    yaw = math.pi / 2 + 0.5
    cloud = _book(0.6, 0.09, 0.23, 0.16, yaw=yaw)
    cand = edge_pinch.pinch_candidates(cloud, 0.835, 0.8, n, e)[0]
    held = edge_pinch.held_edge(cand.pose, cloud, 0.835, 0.8)
    assert held["depth"] * held["span"] > 1.3 * 0.23 * 0.16  # the box along the hand
    book = sapien.Pose([0.6, 0.09, 0.8175], [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    rel = cand.pose.inv() * book
    own = {**held, "in_hand": list(rel.p), "in_hand_q": list(rel.q), "length": 0.23, "width": 0.16}
    n2, e2 = edge_pinch.facing_edge((0.0, 2.0, 1.0, 3.0), (0.5, 1.5))
    table = (0.0, 2.0, 0.85, 3.0)
    release, centre = edge_pinch.put_down_poses(own, n2, e2, np.array([0.5, 1.6]), 0.7, lambda *a: True, table)[0]
    c, length, width, turned = edge_pinch.lying_at(own, release, centre, math.pi / 2)
    assert (length, width) == (0.23, 0.16)
    # the skew in the hand is kept: the book lies 29 degrees off square to this table's edge too
    assert abs(math.remainder(turned - math.pi / 2, math.pi)) == pytest.approx(0.5, abs=0.05)
    assert np.linalg.norm(c - centre) < 0.03
    # the corners of the box along the hand: the book's rectangle (and its clearance) leaves them free
    corners = [centre + np.array([sx * held["span"], sy * held["depth"]]) / 2 * 0.9 for sx in (-1, 1) for sy in (-1, 1)]
    clear = [k for k in corners if edge_pinch.footprint_free(np.array([[k[0], k[1], 0.75]] * 10), 0.7, c, length,
                                                             width, turned)]
    assert len(clear) == 4
    busy = np.array([[clear[0][0], clear[0][1], 0.75]] * 10)

    def free(*a):
        return edge_pinch.footprint_free(busy, 0.7, *a)

    assert edge_pinch.put_down_poses(own, n2, e2, np.array([0.5, 1.6]), 0.7, free, table)[0][1] \
        == pytest.approx(centre)
    # taken as the box along the hand, that stretch is not free
    square = {k: v for k, v in own.items() if k != "in_hand_q"}
    assert edge_pinch.put_down_poses(square, n2, e2, np.array([0.5, 1.6]), 0.7, free, table)[0][1] \
        != pytest.approx(centre)


def test_the_hand_turns_a_hanging_object_level_high_enough_for_it_to_clear_the_top_first():
    rises = edge_pinch.level_rises({"depth": 0.23})
    assert rises[0] >= 0.23 + 0.02 and rises[1:] == edge_pinch.LEVEL_RISES


def test_the_hanging_release_sets_the_lower_edge_down_on_the_spot():
    """A book 23 cm deep hanging from the hand, pinched 2 cm off its middle: the release pose puts the middle
    of its lower edge over the spot, HANG_DROP above the surface, whichever way the fingers close."""
    size = (0.23, 0.16, 0.035)
    # in the hand's frame: its depth along the way the hand points (hanging 12 cm down from gripper_link), its
    # thickness across the fingers (their closing direction), its span beside them, 2 cm off the middle
    rot = np.stack([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]], axis=1)
    offset = sapien.Pose([0.12, 0.0, 0.02], matrix_to_quat(rot))
    for yaw in (0.3, 0.3 + math.pi):
        release = edge_pinch.hanging_release(size, offset, (1.0, 2.0), 0.7, yaw)
        box = (release * offset).to_transformation_matrix()
        signs = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)], dtype=np.float64)
        corners = (signs * np.asarray(size) / 2) @ box[:3, :3].T + box[:3, 3]
        low = corners[:, 2].min()
        assert low == pytest.approx(0.7 + edge_pinch.HANG_DROP, abs=1e-6)
        assert corners[corners[:, 2] < low + 1e-3, :2].mean(0) == pytest.approx([1.0, 2.0], abs=1e-6)
        closing = release.to_transformation_matrix()[:3, 1]
        assert closing[:2] == pytest.approx([math.cos(yaw), math.sin(yaw)], abs=1e-6)
        # leaning, its lower edge is still on the spot, and its top leans away from the closing direction
        leaned = edge_pinch.hanging_release(size, offset, (1.0, 2.0), 0.7, yaw, edge_pinch.HANG_LEAN)
        box = (leaned * offset).to_transformation_matrix()
        corners = (signs * np.asarray(size) / 2) @ box[:3, :3].T + box[:3, 3]
        low = corners[:, 2].min()
        assert low == pytest.approx(0.7 + edge_pinch.HANG_DROP, abs=1e-6)
        assert corners[corners[:, 2] < low + 1e-3, :2].mean(0) == pytest.approx([1.0, 2.0], abs=1e-6)
        assert float((box[:2, 3] - [1.0, 2.0]) @ [math.cos(yaw), math.sin(yaw)]) < -0.01  # past the edge it stands on


def test_the_hanging_carry_turns_the_hand_in_the_plane_it_lifted_in():
    pose = edge_pinch.level_pinch(0.0, 0.0, 1.0, math.pi / 2, up=True)  # pointing +y, fingers closing vertically
    yaws = edge_pinch.hang_yaws(pose, 0.0)
    assert yaws[0] == pytest.approx(math.pi / 2)  # gripper y along where the hand pointed: pitched straight down
    assert len(yaws) == 4
    down = edge_pinch.level_pinch(0.0, 0.0, 1.0, math.pi / 2, up=False)
    assert math.cos(edge_pinch.hang_yaws(down, 0.0)[0] + math.pi / 2) == pytest.approx(1.0)


def test_a_pinched_book_is_levered_round_between_the_pads_only_when_the_hand_twists():
    level = edge_pinch.level_pinch(0.0, 0.0, 1.0, math.pi / 2, up=True)  # pointing +y, fingers closing vertically
    centre = np.array([0.15, 0.0, 0.0])  # the book's centre 15 cm ahead of the hand, along it
    assert edge_pinch.pivot_load(level, centre) == pytest.approx(0.0, abs=1e-6)  # its weight presses across
    hanging = top_down(0.0, 0.0, 1.0, edge_pinch.hang_yaws(level, 0.0)[0])
    assert edge_pinch.pivot_load(hanging, centre) == pytest.approx(0.0, abs=1e-6)  # it hangs in line
    # the level hand rolled a quarter turn about itself: the fingers close sideways, the book sticks out level
    # in a vertical plane and its whole weight turns it about the pinch
    m = level.to_transformation_matrix()[:3, :3]
    rolled = m @ np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    twisted = sapien.Pose(level.p, matrix_to_quat(rolled))
    assert edge_pinch.pivot_load(twisted, centre) == pytest.approx(1.0, abs=1e-6)
    half = sapien.Pose(level.p, matrix_to_quat(m @ np.array([[1.0, 0.0, 0.0], [0.0, 0.7071, -0.7071],
                                                                [0.0, 0.7071, 0.7071]])))
    assert 0.6 < edge_pinch.pivot_load(half, centre) < 0.8


def test_the_worst_twist_along_a_move_is_found_between_its_ends():
    level = edge_pinch.level_pinch(0.0, 0.0, 1.0, math.pi / 2, up=True)
    m = level.to_transformation_matrix()[:3, :3]

    def fk(q):  # the hand rolled about its own pointing axis by q[0] and back by q[1]
        a = float(q[0] - q[1])
        roll = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(a), -math.sin(a)], [0.0, math.sin(a), math.cos(a)]])
        return sapien.Pose(level.p, matrix_to_quat(m @ roll))

    centre = np.array([0.15, 0.0, 0.0])
    start, cancelling = np.zeros(7), np.zeros(7)
    cancelling[0] = cancelling[1] = math.pi / 2  # two joints that turn together and cancel: no roll
    assert edge_pinch.worst_pivot_load(fk, start, start, centre) == pytest.approx(0.0, abs=1e-6)
    goal = np.zeros(7)
    goal[0] = math.pi / 2
    assert edge_pinch.worst_pivot_load(fk, start, goal, centre) == pytest.approx(1.0, abs=1e-6)
    assert edge_pinch.worst_pivot_load(fk, start, cancelling, centre) == pytest.approx(0.0, abs=1e-6)


def test_another_object_in_the_drags_way_is_noticed():
    n = np.array([0.0, -1.0])
    cloud = _book(0.6, 0.3, 0.23, 0.16, yaw=math.pi / 2)
    slide = edge_pinch.plan_slide(cloud, 0.835, n, 0.0)
    mug_in_the_way = _book(0.62, 0.1, 0.08, 0.08)  # between the book and the edge
    mug_aside = _book(0.9, 0.1, 0.08, 0.08)
    mug_behind = _book(0.6, 0.55, 0.08, 0.08)
    assert edge_pinch.in_the_way(cloud, slide, [mug_in_the_way, mug_aside, mug_behind]) == 1
    assert edge_pinch.in_the_way(cloud, slide, [mug_aside, mug_behind]) == 0


def test_a_book_carried_hanging_has_its_bottom_a_book_length_below_the_hand():
    """The placer's `held_bottom` for an object pinched by its edge: the lowest corner of its box in the hand
    as the hand is now (the grasp's `below_tcp` is for the level hand), so the stand-off and the rise over
    a high top are those of the hanging book."""
    import sapien

    from skills.perception_placing import held_bottom

    cloud = _book(0.6, 0.115 - 0.06, 0.23, 0.16, yaw=math.pi / 2)
    cand = edge_pinch.pinch_candidates(cloud, 0.835, 0.8, np.array([0.0, -1.0]), 0.0)[0]
    centre = sapien.Pose([0.6, 0.055, 0.8175], [math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)])
    rel = cand.pose.inv() * centre
    held = {**edge_pinch.held_edge(cand.pose, cloud, 0.835, 0.8), "in_hand": list(rel.p), "in_hand_q": list(rel.q),
            "length": 0.23, "width": 0.16, "height": 0.035}

    class Hand:
        def __init__(self, pose):
            self.pose = pose

        def tcp_pose(self):
            return self.pose

    assert held_bottom(Hand(cand.pose), held) == pytest.approx(0.8, abs=1e-6)  # level, as it was pinched
    from skills.approach import top_down

    hanging = top_down(0.3, 0.0, 1.2, edge_pinch.hang_yaws(cand.pose, 0.0)[0])
    bottom = held_bottom(Hand(hanging), held)
    # the book's length below the hand, less how far into it the fingers reach past gripper_link
    assert bottom == pytest.approx(1.2 - (0.23 + held["edge_in"]), abs=0.005)


def test_a_sofas_back_and_arms_wall_its_sides_off():
    from skills.mapping_oracle import spec_map
    from worlds.generator import generate

    spec = generate(100, "w100")
    sofa = spec.receptacle("rec2")
    table = spec.receptacle("rec12")
    assert sofa.kind == "sofa" and sofa.yaw == 0.0 and table.kind == "table"
    # its seat's middle: only the front (+y, away from its back) is open; the arms wall off the ends there
    sides = edge_pinch.open_edges(spec_map(spec), sofa.id, sofa.top_height, sofa.position[:2])
    assert [tuple(n) for n, _ in sides] == [(0.0, 1.0)]
    assert sides[0][1] == pytest.approx(sofa.footprint[3])
    # a table's four sides are open, the nearest to the object first
    x0, y0, x1, y1 = table.footprint
    sides = edge_pinch.open_edges(spec_map(spec), table.id, table.top_height, (x1 - 0.1, (y0 + y1) / 2))
    assert len(sides) == 4 and tuple(sides[0][0]) == (1.0, 0.0)


class _ArmAlongX:
    """A stand-in for the planner's IK (test double): a 7-joint arm whose upperarm roll (joint 2) turns
    `rate` radians per metre of the hand's x, given back within +-pi as mplib's solver does, and whose
    shoulder (joint 0) sweeps `sweep` radians at once between x = 0.10 and 0.11, as near a singularity."""

    def __init__(self, rate: float = 8.0, sweep: float = 0.0):
        self.rate, self.sweep = rate, sweep

    def _q(self, pose) -> np.ndarray:
        x = float(pose.p[0])
        q = np.zeros(7)
        q[2] = math.remainder(self.rate * x + 3.0, 2 * math.pi)
        q[0] = self.sweep * min(1.0, max(0.0, (x - 0.10) / 0.01))
        return q

    def ik(self, pose):
        return self._q(pose)

    def iks(self, pose, n_init=4, seed=None):
        return [self._q(pose)]


def _line(n: int, step: float = 0.03) -> list:
    return [sapien.Pose([k * step, 0.0, 0.9]) for k in range(n)]


def test_the_drags_arm_chain_follows_a_roll_joint_past_a_half_turn_and_halves_steps_near_a_singularity():
    from skills.perception_grasping import drag_chain

    chain, reached = drag_chain(_ArmAlongX(), _line(8))  # the roll passes pi at x = 0.018
    assert reached == 8
    assert np.diff([q[2] for q in chain]) == pytest.approx(0.24)  # no full turn between two configurations
    # the shoulder swings 0.5 rad over a centimetre: a 3 cm step jumps too far, a quarter step does not
    chain, reached = drag_chain(_ArmAlongX(rate=1.0, sweep=0.5), _line(8))
    assert reached == 8 and len(chain) > 8
    # ... but a swing of 1.5 rad over a centimetre is another branch of the arm: the chain stops before it
    chain, reached = drag_chain(_ArmAlongX(rate=1.0, sweep=1.5), _line(8))
    assert reached == 4 and float(chain[-1][0]) == pytest.approx(0.0)


def test_a_dragged_book_looked_for_farther_out_is_told_from_a_remote_control_beside_it():
    from skills.perception import Segment
    from skills.perception_grasping import flat_like

    def seg(length: float, width: float, thick: float) -> Segment:
        top = _book(0.0, 0.0, length, width, bottom=0.8, thick=thick)
        pts = np.vstack([top, top - [0.0, 0.0, thick]])
        return Segment(1, len(pts), pts, pts.mean(0), (0.0, 0.0))

    first = (0.035, 0.231, 0.163)  # height, length, width as first seen
    assert flat_like(seg(0.23, 0.16, 0.035), first)
    assert not flat_like(seg(0.14, 0.05, 0.022), first)  # a remote control: too short across
    assert not flat_like(seg(0.23, 0.16, 0.09), first)  # a box that size but standing higher
    strip = seg(0.28, 0.004, 0.03)  # a top's edge seen as a strip as long as the book's diagonal, no width
    assert abs(strip.extent - math.hypot(0.231, 0.163)) < 0.01 and not flat_like(strip, first)


class _ReachEdge:
    """Stand-ins (test doubles) for the planner and robot at the edge of the arm's reach: IK finds the
    pre-grasp once (`solves` calls succeed, then none), no pose is reached by a planned pose move, and an
    RRT to a configuration records its goal."""

    def __init__(self, solves: int = 2):
        self.solves, self.goals, self.last_status = solves, [], ""

    def ik(self, pose, n_init=12, more=0):
        self.solves -= 1
        return np.full(7, 0.5) if self.solves >= 0 else None

    def unstick(self, toward):
        pass

    def plan_pose(self, pose, **kwargs):
        self.last_status = "IK Failed!"
        return None

    def plan_qpos(self, goal, **kwargs):
        self.goals.append(np.asarray(goal))
        self.last_status = "RRT failed"
        return None

    def set_gripper(self, *args, **kwargs):
        pass


def test_a_pinchs_pre_grasp_found_by_the_reach_check_is_planned_to_when_ik_misses_it_again():
    from skills.grasping import attempt_grasps
    from skills.perception_grasping import back_into_reach

    cloud = _book(0.6, 0.115 - 0.06, 0.23, 0.16, yaw=math.pi / 2)  # near edge 6 cm past the edge
    cands = edge_pinch.pinch_candidates(cloud, 0.835, 0.8, np.array([0.0, -1.0]), 0.0)
    edge = _ReachEdge(solves=2)  # the grasp pose and its pre-grasp, once
    backed, reached, ordered = back_into_reach(edge, edge, cands)
    assert reached and backed == 0.0 and ordered[0].pre_q == pytest.approx([0.5] * 7)
    detail = {}
    assert attempt_grasps(edge, edge, ordered[:2], detail, hold=None, planning_time=0.1) is None
    assert len(edge.goals) == 1 and edge.goals[0] == pytest.approx(np.full(7, 0.5))  # only the one solved
    assert "configuration found before" in detail["failed_pre"][0]


def test_the_ik_tries_more_random_starts_where_asked_and_the_first_find_nothing():
    from skills.motion import IK_MORE_STARTS, ArmPlanner

    planner, starts = ArmPlanner.__new__(ArmPlanner), []

    def iks(pose, n_init=12, seed=None):
        starts.append(n_init)
        return [np.zeros(7)] if n_init >= IK_MORE_STARTS else []

    planner.iks = iks
    assert planner.ik(sapien.Pose()) is None and starts == [12]  # more only where asked for: they cost time
    starts.clear()
    assert planner.ik(sapien.Pose(), more=IK_MORE_STARTS) is not None and starts == [12, IK_MORE_STARTS]


class _PressedHand:
    """Stand-ins (test doubles) for a hand pressed on a dragged book: no lift in `lifts` is reachable by a
    pose move; a straight joint-space move is, if `straight_ok`."""

    def __init__(self, straight_ok: bool):
        self.straight_ok, self.asked, self.followed, self.last_status = straight_ok, [], [], ""

    def tcp_pose(self):
        return sapien.Pose([0.7, 0.0, 1.0])

    def arm_qpos(self):
        return np.full(7, 0.2)

    def plan_pose(self, pose, **kwargs):
        self.asked.append(np.asarray(pose.p))
        self.last_status = "screw plan failed"
        return None

    def straight(self, goal):
        self.goal = np.asarray(goal)
        return np.stack([goal]) if self.straight_ok else None

    def follow(self, traj, **kwargs):
        self.followed.append(traj)


def test_the_hand_is_lifted_off_a_dragged_book_by_the_shoulder_where_no_lift_pose_is_reached():
    from skills.perception_grasping import lift_off

    hand = _PressedHand(straight_ok=True)
    assert lift_off(hand, hand, np.array([-1.0, 0.0, 0.0]))
    rises = [p[2] - 1.0 for p in hand.asked]
    assert rises == pytest.approx([dz for dz, _ in edge_pinch.DRAG_LIFTS])
    assert hand.asked[2][0] == pytest.approx(0.7 - 0.03)  # on along the drag, towards the robot
    assert hand.goal[1] == pytest.approx(0.2 - edge_pinch.SHOULDER_RAISE) and len(hand.followed) == 1
    assert not lift_off(_PressedHand(straight_ok=False), _PressedHand(straight_ok=False), np.array([-1.0, 0, 0]))


def test_a_cloud_grown_into_a_neighbour_far_from_where_the_object_was_seen_is_cut_back_to_its_segment():
    from skills import perception
    from skills.perception import Segment
    from skills.perception_grasping import MATCH_DISTANCE, grown_or_seed

    def seg(label: int, pts: np.ndarray) -> Segment:
        return Segment(label, len(pts), pts, pts.mean(0), (0.0, 0.0))

    def slab(cx, cy, length, width, thick, bottom=0.8):
        """A box's top face and its sides (what cameras around it see), from 5 mm over its support up."""
        top = _book(cx, cy, length, width, bottom=bottom, thick=thick)
        rim = top[(np.abs(top[:, 0] - cx) > length / 2 - 1e-6) | (np.abs(top[:, 1] - cy) > width / 2 - 1e-6)]
        sides = [rim - [0.0, 0.0, dz] for dz in np.linspace(0.0, thick - 0.005, 6)[1:]]
        return np.vstack([top, *sides])

    book = seg(1, slab(0.62, 0.0, 0.23, 0.16, 0.03))
    case = seg(2, slab(0.395, 0.0, 0.21, 0.08, 0.05))  # 1 cm from the book's end, higher than it
    grown = perception.grow_cloud(book, [case], 0.8)
    assert len(grown) > len(book.points)  # the premise: the case was grown into
    expected = np.array([0.63, 0.01, 0.82])  # where the image shows the book
    cloud, g, off = grown_or_seed(book, grown, 0.8, expected, MATCH_DISTANCE)
    assert off > MATCH_DISTANCE and len(cloud) == len(book.points)
    assert math.dist((g.x, g.y), (0.62, 0.0)) < 0.01
    # an object grown whole from a piece of it (a tray's two halves): its grasp stays near, the whole is kept
    half, other = seg(1, slab(0.6, 0.0, 0.12, 0.2, 0.04)), seg(2, slab(0.725, 0.0, 0.12, 0.2, 0.04))
    whole = perception.grow_cloud(half, [other], 0.8)
    cloud, _, off = grown_or_seed(half, whole, 0.8, np.array([0.62, 0.0, 0.82]), MATCH_DISTANCE)
    assert off == 0.0 and len(cloud) == len(whole) > len(half.points)


def test_a_short_move_takes_the_next_ik_branchs_straight_path_where_the_nearest_strays():
    from skills.motion import STRAIGHT_IKS, ArmPlanner

    planner = ArmPlanner.__new__(ArmPlanner)
    branches = [np.full(7, float(k)) for k in range(6)]  # nearest first; only branch 2's path keeps to the line
    planner.iks = lambda pose, n_init=12, seed=None: list(branches)
    planner.straight = lambda q, use_attach=False: np.stack([q])
    planner.strays = lambda path, pose: 0.0 if path[0][0] == 2.0 else 0.2
    planner.plan_screw = lambda pose, use_attach=False: None
    planner.plan_qpos = lambda q, **kwargs: np.stack([q, q])
    path = planner.plan_pose(sapien.Pose(), rrt=False)
    assert path is not None and path[0][0] == 2.0
    # past STRAIGHT_IKS branches it is left to the screw motion (none here)
    planner.strays = lambda path, pose: 0.0 if path[0][0] == STRAIGHT_IKS else 0.2
    assert planner.plan_pose(sapien.Pose(), rrt=False) is None
    # a move that may be planned takes the nearest branch's straight path whatever its hand does on the way
    assert planner.plan_pose(sapien.Pose(), rrt=True)[0][0] == 0.0


def test_the_corners_of_a_book_hanging_from_the_hand_are_the_robots_own_points():
    """`camera.held_box_points`: a book held by its edge hangs below the hand and reaches past the segment
    under the hand that `drop_self` filters; its corners, seen over a top's front edge, were taken for
    something standing there and no stretch was free to put it down on (w167)."""
    from skills.camera import held_box_points

    cloud = _book(0.6, 0.115 - 0.06, 0.23, 0.16, yaw=math.pi / 2)
    cand = edge_pinch.pinch_candidates(cloud, 0.835, 0.8, np.array([0.0, -1.0]), 0.0)[0]
    centre = sapien.Pose([0.6, 0.055, 0.8175], [math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)])
    rel = cand.pose.inv() * centre
    held = {"edge": True, "in_hand": list(rel.p), "in_hand_q": list(rel.q), "length": 0.23, "width": 0.16,
            "height": 0.035}
    hanging = top_down(0.3, 0.0, 1.2, edge_pinch.hang_yaws(cand.pose, 0.0)[0])

    class Robot:
        def __init__(self, holds: bool):
            self.held, self.cache = (object() if holds else None), {"held_geometry": held}

        def tcp_pose(self):
            return hanging

    book = hanging * sapien.Pose(held["in_hand"], held["in_hand_q"])
    m = book.to_transformation_matrix()
    corners = np.array([[sx * 0.115, sy * 0.08, 0.0] for sx in (-1, 1) for sy in (-1, 1)]) @ m[:3, :3].T + m[:3, 3]
    beside = corners + 0.08 * (corners - book.p) / np.linalg.norm(corners - book.p, axis=1, keepdims=True)
    mask = held_box_points(np.concatenate([corners, beside, [[np.nan] * 3]]), Robot(True))
    assert mask.tolist() == [True] * 4 + [False] * 5
    assert held_box_points(corners, Robot(False)) is None  # let go: what lies below the hand is seen again
    held["edge"] = False
    assert held_box_points(corners, Robot(True)) is None  # held from above: the segment below the hand


def test_a_book_pinched_off_the_middle_of_its_edge_is_carried_with_its_centre_below_the_pinch():
    """`edge_pinch.in_line_tilt`: pointing straight down, a book pinched 9 cm off its edge's middle is levered
    round between the pads by its weight (it swung 43 degrees on the drive, w121); turned about the pinch by
    that tilt it hangs in line, its centre straight below the hand."""
    centre = np.array([0.113, 0.003, -0.089])  # w121's book in gripper_link's frame
    assert edge_pinch.pivot_load(top_down(0.0, 0.0, 1.0, 0.3), centre) > 0.5
    t = edge_pinch.in_line_tilt(centre)
    hand = top_down(0.0, 0.0, 1.0, 0.3, tilt=t)
    assert abs(t) > 0.5 and edge_pinch.pivot_load(hand, centre) < 0.03
    below = hand.to_transformation_matrix()[:3, :3] @ centre
    assert np.linalg.norm(below[:2]) < 0.01 and below[2] < -0.13
    assert edge_pinch.in_line_tilt(np.array([0.14, 0.0, 0.0])) == pytest.approx(0.0)  # pinched in the middle


class _FarReach:
    """Stand-ins (test doubles) for the robot and planner where a level hand has IK solutions only 0.65 m or
    more from the shoulder (as at 1.05 m on Fetch: none in 300 random starts at 0.6 m); the robot stands on the
    y axis south of the edge and backs off along it."""

    def __init__(self, y: float):
        self.y, self.last_status = y, ""

    def ik(self, pose, n_init=12, more=0):
        return np.zeros(7) if abs(float(pose.p[1]) - self.y) >= 0.65 else None

    def base_touches(self):
        return False


def test_the_base_backs_off_until_a_high_pinch_and_its_pre_grasp_are_in_the_level_hands_reach(monkeypatch):
    """A book dragged to a 1.03 m shelf's edge stood 0.34 m from the robot: backed 0.3 m, neither the pinch
    nor its pre-grasp (10 cm nearer) had IK, and it was not grasped (w171, w154); backing on to 0.5 m does. Not
    on a low top, where the pinch with the torso down follows (backed 0.5 m, a coffee table's book was pinched
    with the torso up and its put-down beside a wall found no way: w167)."""
    import skills.perception_grasping as pg

    def back(robot, d, *args):
        robot.y -= d
        return d

    monkeypatch.setattr(pg, "back_straight", back)
    cloud = _book(0.6, 0.115 - 0.06, 0.23, 0.16, yaw=math.pi / 2)  # near edge 6 cm past the edge at y 0
    cands = edge_pinch.pinch_candidates(cloud, 0.835, 0.8, np.array([0.0, -1.0]), 0.0)
    robot = _FarReach(y=float(cands[0].pose.p[1]) - 0.34)
    backed, reached, _ = pg.back_into_reach(robot, robot, cands, edge_pinch.HIGH_BACK_STEPS)
    assert reached and 0.3 < backed <= 0.5 + 1e-9
    robot.y = float(cands[0].pose.p[1]) - 0.34  # a low top's: no further than 0.3 m, the torso goes down next
    assert not pg.back_into_reach(robot, robot, cands)[1]
