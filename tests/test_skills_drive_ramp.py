"""The base driver's ramps (skills/navigation.py `BaseDriver`): neither the speed nor the turn rate jumps
within a control step, since a carried object held by friction is jerked out of the fingers by either; and
the grasper's pull clear of a support after a short lift."""

import math

import pytest

from plugins.types import Pose2D
from skills.navigation import BaseDriver, DriveParams


class _Base:
    """A kinematic base: integrates the commanded (v, w) over each control step."""

    control_freq = 20.0

    def __init__(self, held: dict | None = None):
        self.x = self.y = self.yaw = 0.0
        self.commands: list[tuple[float, float]] = []
        self.cache = {"held_geometry": held} if held is not None else {}

    def base_pose(self) -> Pose2D:
        return Pose2D(self.x, self.y, self.yaw)

    def step(self, base=(0.0, 0.0), n: int = 1) -> None:
        v, w = base
        self.commands.append((v, w))
        dt = 1.0 / self.control_freq
        self.yaw += w * dt
        self.x += v * math.cos(self.yaw) * dt
        self.y += v * math.sin(self.yaw) * dt

    def settle_base(self) -> int:
        return 0


@pytest.mark.parametrize("turn", [math.pi / 2, -2.5])
def test_a_turn_ramps_its_rate_up_and_down_and_ends_on_target(turn):
    base, params = _Base(), DriveParams()
    driver = BaseDriver(base, params)
    driver.turn_to(turn, budget=400)
    driver.stop()
    rates = [0.0] + [w for _, w in base.commands] + [0.0]
    step = params.turn_accel / base.control_freq
    assert max(abs(b - a) for a, b in zip(rates, rates[1:], strict=False)) <= step + 1e-9
    assert max(abs(w) for w in rates) > 0.5 * params.max_turn  # it does turn at speed in between
    assert abs(math.remainder(base.yaw - turn, 2 * math.pi)) < 3 * params.yaw_tol


@pytest.mark.parametrize("held", [{"edge": True}, {"off_centre": True}], ids=["book by its edge", "jar by its rim"])
def test_an_object_held_off_its_centre_is_turned_gently(held):
    from skills.navigation import HANGING_TURN, HANGING_TURN_ACCEL

    base = _Base(held=held)
    driver = BaseDriver(base, DriveParams())
    driver.turn_to(math.pi / 2, budget=400)
    driver.stop()
    rates = [0.0] + [w for _, w in base.commands] + [0.0]
    assert max(abs(w) for w in rates) == pytest.approx(HANGING_TURN, abs=1e-9)
    assert max(abs(b - a) for a, b in zip(rates, rates[1:], strict=False)) <= HANGING_TURN_ACCEL / 20.0 + 1e-9
    assert abs(base.yaw - math.pi / 2) < 0.1
    held_otherwise = _Base(held={"edge": False})
    BaseDriver(held_otherwise, DriveParams()).turn_to(math.pi / 2, budget=400)
    assert max(abs(w) for _, w in held_otherwise.commands) > HANGING_TURN + 0.1


def test_a_drive_ramps_speed_and_turn_rate_along_a_path():
    base, params = _Base(), DriveParams()
    driver = BaseDriver(base, params)
    driver.follow([(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)], math.pi)
    cmds = [(0.0, 0.0)] + base.commands
    speed_step, turn_step = params.accel / base.control_freq, params.turn_accel / base.control_freq
    assert max(abs(b[0] - a[0]) for a, b in zip(cmds, cmds[1:], strict=False)) <= speed_step + 1e-9
    assert max(abs(b[1] - a[1]) for a, b in zip(cmds, cmds[1:], strict=False)) <= turn_step + 1e-9
    assert math.hypot(base.x - 1.0, base.y - 1.0) < 3 * params.pos_tol


@pytest.mark.parametrize("lift, backs", [(0.05, True), (0.06, True), (0.12, False)])
def test_after_a_short_lift_the_base_backs_straight_away_slowly(lift, backs):
    """A lift shorter than LIFT leaves the object just above its support's top (a kettle by its knob off a
    1.03 m shelf): the base pulls it clear, straight back, before the arm folds in; a full lift needs no move."""
    from skills.grasping import BACK_AFTER_SHORT_LIFT, BACK_SPEED, pull_clear

    base = _Base()
    base.yaw = 0.7
    backed = pull_clear(base, lift)
    gone = math.hypot(base.x, base.y)
    if not backs:
        assert backed == 0.0 and not base.commands
        return
    assert backed == pytest.approx(gone) and gone == pytest.approx(BACK_AFTER_SHORT_LIFT, abs=0.02)
    assert math.atan2(-base.y, -base.x) == pytest.approx(0.7, abs=1e-6)  # straight back along its heading
    assert base.yaw == 0.7 and all(w == 0.0 for _, w in base.commands)
    assert min(v for v, _ in base.commands) >= -BACK_SPEED - 1e-9


@pytest.mark.parametrize("speed, way", [(0.1, -1.0), (-0.1, 1.0)], ids=["back", "in"])
def test_a_straight_move_goes_its_distance_back_or_in_slowly(speed, way):
    """`back_straight`: straight back from the furniture, or (a negative speed) straight in towards it, as the
    placer creeps in once a held object clears the top, its distance and no further, without turning."""
    from skills.navigation import back_straight

    base = _Base()
    base.yaw = -1.2
    moved = back_straight(base, 0.3, speed)
    assert moved == pytest.approx(0.3, abs=0.01)
    along = base.x * math.cos(-1.2) + base.y * math.sin(-1.2)
    assert along == pytest.approx(way * moved, abs=1e-6)  # along the heading, the right way
    assert base.yaw == -1.2 and max(abs(v) for v, _ in base.commands) <= abs(speed) + 1e-9
