"""How the placer plans its way above the free spots (skills/perception_placing.py): the obstacles it takes
from what the camera saw, and the one slow retry of a pose RRTConnect ran out of time for."""

import numpy as np
import pytest

from skills.perception import Plane
from skills.perception_placing import above_plane_boxes, plans_in_turn

FOOTPRINT = (0.0, 0.0, 0.8, 0.4)  # the shelf: x0, y0, x1, y1


def _column(x: float, y: float, z0: float, z1: float, n: int = 20) -> np.ndarray:
    return np.stack([np.full(n, x), np.full(n, y), np.linspace(z0, z1, n)], axis=1)


def test_only_what_stands_over_the_furniture_is_an_obstacle():
    plane = Plane(z=1.0, xy=np.zeros((0, 2)))
    on_shelf = _column(0.32, 0.2, 1.0, 1.2)  # a vase on the shelf top
    in_front = _column(0.32, 0.62, 1.05, 1.3)  # the robot's own hand, where the self-filter missed it
    points = np.concatenate([on_shelf, in_front])[:, None, :]
    names = [name for name, _, _ in above_plane_boxes(points, plane, (0.3, 0.3), footprint=FOOTPRINT)]
    assert names == ["above6_4"]  # the vase's cell only
    everything = [name for name, _, _ in above_plane_boxes(points, plane, (0.3, 0.3))]
    assert sorted(everything) == ["above6_12", "above6_4"]  # without a footprint the hand's points count too


def test_a_box_just_beside_the_edge_still_counts():
    plane = Plane(z=1.0, xy=np.zeros((0, 2)))
    overhang = _column(0.32, 0.42, 1.02, 1.2)[:, None, :]  # a book's overhang, 2 cm past the edge
    assert len(above_plane_boxes(overhang, plane, (0.3, 0.3), footprint=FOOTPRINT)) == 1


class _Planner:
    """Plans that fail as listed: "rrt" (out of time), "ik" (unreachable), or succeed with a path."""

    def __init__(self, outcomes: dict[str, list[str]]):
        self.outcomes = {k: list(v) for k, v in outcomes.items()}
        self.calls: list[tuple[str, float]] = []
        self.last = ""

    def plan(self, name: str, budget: float):
        self.calls.append((name, budget))
        self.last = self.outcomes[name].pop(0)
        return None if self.last in ("rrt", "ik") else f"path-{name}"


def test_the_first_pose_rrt_missed_gets_one_slow_try_at_the_end():
    planner = _Planner({"a": ["ik"], "b": ["rrt", "ok"], "c": ["rrt", "ok"], "d": ["ik"]})
    got = list(plans_in_turn(["a", "b", "c", "d"], planner.plan, lambda: planner.last == "rrt", 1.0, 4.0))
    assert planner.calls == [("a", 1.0), ("b", 1.0), ("c", 1.0), ("d", 1.0), ("b", 4.0)]
    assert got[-1] == ("b", "path-b", True)
    assert [path for _, path, _ in got[:4]] == [None, None, None, None]


def test_no_slow_try_when_a_pose_was_reached_or_none_was_missed_for_time():
    planner = _Planner({"a": ["rrt"], "b": ["ok"]})
    stream = plans_in_turn(["a", "b"], planner.plan, lambda: planner.last == "rrt", 1.0, 4.0)
    assert next(stream)[1] is None
    assert next(stream) == ("b", "path-b", False)  # the caller puts the object down here and stops asking
    planner = _Planner({"a": ["ik"], "b": ["ik"]})
    assert [slow for *_, slow in plans_in_turn(["a", "b"], planner.plan, lambda: planner.last == "rrt", 1.0, 4.0)] \
        == [False, False]


def _top(x0: float, y0: float, x1: float, y1: float, z: float, step: float = 0.01):
    """A seen square top: its plane and its points (N x 1 x 3)."""
    xs, ys = np.meshgrid(np.arange(x0, x1 + 1e-9, step), np.arange(y0, y1 + 1e-9, step), indexing="ij")
    xy = np.stack([xs.ravel(), ys.ravel()], axis=1)
    return Plane(z=z, xy=xy), np.concatenate([xy, np.full((len(xy), 1), z)], axis=1)[:, None, :]


def test_a_plate_wider_than_the_top_fits_with_its_rim_over_the_edge():
    from skills.perception import free_spots

    plane, points = _top(0.0, 0.0, 0.26, 0.26, 0.6)  # a nightstand top 26 cm square
    assert free_spots(plane, points, 0.13, (0.13, -0.5), 1.5) == []  # a 26 cm plate does not fit all on it
    spots = free_spots(plane, points, 0.13, (0.13, -0.5), 1.5, overhang=0.3)
    assert spots and all(0.05 < x < 0.21 and 0.05 < y < 0.21 for x, y, *_ in spots)  # the centre stays well in


def test_what_stands_beyond_the_edge_still_blocks_an_overhanging_rim():
    from skills.perception import free_spots

    plane, points = _top(0.0, 0.0, 0.26, 0.26, 0.6)
    lamp = _column(0.13, 0.27, 0.55, 0.9)[:, None, :]  # beside the top, under where the rim would reach
    spots = free_spots(plane, np.concatenate([points, lamp]), 0.13, (0.13, -0.5), 1.5, overhang=0.3)
    assert spots, "room is left on the side away from the lamp"
    assert all(np.hypot(x - 0.13, y - 0.27) >= 0.13 + 0.02 - 0.005 for x, y, *_ in spots)  # rim and edge margin clear


def test_the_planner_carries_a_book_held_by_its_edge_as_its_own_box():
    """A 28 x 20 cm book held by its edge is a 28 x 20 cm box about its own frame in the hand, not the 34 cm
    square of its footprint's diagonal (which its hanging release set down by the square's lowest corner, and
    which straight moves checked against the furniture); an object held otherwise keeps the square."""
    from skills.perception_placing import held_box

    q = [0.9239, 0.0, 0.3827, 0.0]
    held = {"below_tcp": 0.02, "radius": 0.171, "height": 0.04, "length": 0.28, "width": 0.2,
            "in_hand": [0.1, 0.0, 0.02], "in_hand_q": q, "edge": True}
    size, pose = held_box(None, held)
    assert size == [0.28, 0.2, 0.04]
    assert np.allclose(pose.p, [0.1, 0.0, 0.02]) and np.allclose(pose.q, q)
    size, pose = held_box(None, {**held, "edge": False})
    assert size == [0.342, 0.342, 0.04] and np.allclose(pose.q, q)


def test_a_book_let_fall_from_hanging_may_reach_a_little_past_the_tops_edge_where_nothing_else_fits():
    """A 29 x 22 cm book over a 48 x 54 cm washing machine top with a banana on it: 1 cm too little room for
    it and its clearance all on the top, room with its side a little over the edge; its centre stays on."""
    from skills.perception_placing import HANG_OVERHANG, hanging_spots

    plane, points = _top(0.0, 0.0, 0.48, 0.54, 0.8)
    banana = np.concatenate([_column(x, y, 0.8, 0.83) for x in (0.14, 0.19) for y in np.arange(0.17, 0.32, 0.02)])
    held = {"depth": 0.286, "span": 0.223}
    spots, overhang = hanging_spots(plane, np.concatenate([points, banana[:, None, :]]), held, (0.3, 0.9))
    assert spots and overhang == HANG_OVERHANG
    assert all(0.19 + 0.1 < x < 0.48 - 0.08 for x, *_ in spots)  # beside the banana, the centre well on the top
    # with nothing on the top it all fits there
    spots, overhang = hanging_spots(plane, points, held, (0.3, 0.9))
    assert spots and overhang == 0.0


class _Hand:
    """The robot and planner doubles `centre_open_hand` sees: where the hand is, which straight moves are free."""

    def __init__(self, z: float, free: bool):
        self.z, self.free, self.asked = z, free, []

    def tcp_pose(self):
        import sapien

        return sapien.Pose([0.5, 0.0, self.z])

    def plan_pose(self, pose, rrt=True, **_):
        self.asked.append((float(pose.p[2]), rrt))
        return [pose.p[2]] if self.free else None

    def follow(self, path):
        self.z = float(path[-1])


def test_the_open_hand_centres_on_a_let_go_book_before_withdrawing():
    """A 4.3 cm book let go on a 0.7 m top, the arm sunk 1.8 cm below its middle once it let go: the open
    upper finger (5 cm over the hand) lay on its top and the withdrawal dragged it off. The hand goes straight
    back up to the book's middle, by a short straight move; let go from 2 cm up it comes down to it instead;
    already there, or where that move is not free, it stays."""
    from skills.perception_placing import centre_open_hand

    held = {"height": 0.043}
    hand = _Hand(0.709, free=True)
    at, moved = centre_open_hand(hand, hand, 0.705 + held["height"] / 2)
    assert hand.asked == [(pytest.approx(0.7265), False)] and at.p[2] == pytest.approx(0.7265)
    assert moved == pytest.approx(0.018, abs=1e-3)
    hand = _Hand(0.7485, free=True)
    assert centre_open_hand(hand, hand, 0.705 + held["height"] / 2)[1] == pytest.approx(-0.022, abs=1e-3)
    hand = _Hand(0.7275, free=True)
    assert centre_open_hand(hand, hand, 0.705 + held["height"] / 2)[1] == 0.0 and not hand.asked
    hand = _Hand(0.709, free=False)
    at, moved = centre_open_hand(hand, hand, 0.705 + held["height"] / 2)
    assert moved == 0.0 and at.p[2] == pytest.approx(0.709)


def test_a_hand_above_the_let_go_books_middle_withdraws_down_to_it_on_the_way():
    """Let go from 2 cm over the release pose (no straight way down there), the book's edge lies on the open
    lower finger: the hand withdraws back and down to the book's middle in one straight move (the finger
    leaves the edge at once), level only where that move is not free; a centred hand withdraws level."""
    import sapien

    from skills.perception_placing import withdraw_level

    held = {"height": 0.043, "edge_in": 0.005}
    release = sapien.Pose([0.5, 0.0, 0.76])
    hand = _Hand(0.76, free=True)
    _, how = withdraw_level(hand, hand, release, held, 0.7265)
    assert hand.asked == [(pytest.approx(0.7265), False)] and how == "arm, down"
    hand = _Hand(0.7265, free=True)
    _, how = withdraw_level(hand, hand, sapien.Pose([0.5, 0.0, 0.7265]), held, 0.7265)
    assert hand.asked == [(pytest.approx(0.7265), False)] and how == "arm"


def test_a_hand_whose_way_down_is_not_free_withdraws_level():
    """Where the move back and down is not free, the level one is taken (and the base's only after that)."""
    import sapien

    from skills.perception_placing import withdraw_level

    class _Level(_Hand):
        def plan_pose(self, pose, rrt=True, **_):
            self.asked.append((float(pose.p[2]), rrt))
            return [pose.p[2]] if abs(pose.p[2] - 0.76) < 1e-6 else None

    hand = _Level(0.76, free=True)
    _, how = withdraw_level(hand, hand, sapien.Pose([0.5, 0.0, 0.76]), {"height": 0.043}, 0.7265)
    assert [z for z, _ in hand.asked] == pytest.approx([0.7265, 0.76]) and how == "arm"


class _Top:
    """A map with one surface (what `reachable_on_top` reads: `receptacle(id).footprint`)."""

    def __init__(self, footprint):
        from plugins.roles.mapping import Surface

        self.surface = Surface("s0", 0.5, footprint)

    def receptacle(self, surface_id):
        return self.surface


def _floor(free_x_from: float):
    """A 6 x 6 m floor grid (5 cm cells) free only where x >= `free_x_from` (a wall of furniture west of it)."""
    from plugins.roles.mapping import CELL, FloorGrid

    xs = (np.arange(120) + 0.5) * CELL
    return FloorGrid(np.tile(xs >= free_x_from, (120, 1)), 0.0, 0.0)


def test_a_put_down_pointed_out_of_reach_aims_at_the_reachable_part_of_the_top():
    """A 2 x 2 m bed standing in a corner (only its east side has floor): the point the user picked 0.3 m
    from its west edge is 2 m from any shoulder, so the put-down aims 0.75 m from the shoulder at the east
    stand-off, on the line towards it; a point in reach is kept as it is."""
    from skills.approach import PLACE_REACH, reachable_on_top, shoulder_xy_at, stand_offs

    top, floor = _Top((1.0, 1.0, 3.0, 3.0)), _floor(3.2)
    far = (1.3, 2.0)
    aim = reachable_on_top(top, "s0", far, floor)
    best = stand_offs(top, "s0", aim, floor)[0]
    assert best.side == "east" and best.reach <= PLACE_REACH + 0.02
    assert 1.1 <= aim[0] <= 2.9 and 1.1 <= aim[1] <= 2.9 and aim[0] > far[0]  # on the top, moved towards the robot
    sx, sy = shoulder_xy_at(stand_offs(top, "s0", far, floor)[0].pose)
    cross = (aim[0] - sx) * (far[1] - sy) - (aim[1] - sy) * (far[0] - sx)
    assert abs(cross) < 1e-6  # on the line from the shoulder to what was pointed at
    near = (2.6, 1.8)
    assert reachable_on_top(top, "s0", near, floor) == near
    assert reachable_on_top(top, "s0", far, _floor(0.0)) == far  # the west side's floor is free: in reach


def test_a_stand_off_past_a_sides_end_when_no_spot_level_with_a_side_is_free():
    """A washing machine in a nook (0.6 m square; the base fits only up and to the left of its north-west
    corner: a wall, a twin and a third machine around it): no stand-off level with any side is free, so the
    base stands past the north side's west end and faces the target across the corner, within reach."""
    from plugins.roles.mapping import CELL, FloorGrid
    from skills.approach import OUT_OF_REACH, PAST_END, STANDOFF, stand_offs

    xs = (np.arange(60) + 0.5) * CELL
    free = (xs[None, :] <= 0.9) & (xs[:, None] >= 1.85)  # rows are y, columns x
    top = _Top((1.0, 1.0, 1.6, 1.6))
    options = stand_offs(top, "s0", (1.3, 1.3), FloorGrid(free, 0.0, 0.0))
    assert [o.side for o in options] == ["north"]
    best = options[0]
    assert (best.pose.x, best.pose.y) == pytest.approx((1.0 - PAST_END, 1.6 + STANDOFF))
    assert best.reach < OUT_OF_REACH
    assert best.pose.yaw == pytest.approx(np.arctan2(1.3 - best.pose.y, 1.3 - best.pose.x))  # across the corner
