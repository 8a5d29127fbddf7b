"""The guarded lowering of the placer (skills/perception_placing.py `lower_until_contact`) on a one-joint
stand-in for the arm: it must stop where the held object meets the surface, and not where an arm that is
slow under its load merely trails its command (a plate was let go 10 cm above a bed that way)."""

import numpy as np
import pytest
import sapien

from skills.perception_placing import GUARD, lower_until_contact


class _Arm:
    """Robot and planner in one: joint 0 is the hand's commanded height; the hand follows the command as a
    first-order lag (`follow` = share of the gap closed per control step) and cannot go below `floor`."""

    def __init__(self, z: float, floor: float, follow: float):
        self.z, self.floor, self.gain = z, floor, follow
        self.cmd = np.zeros(7)
        self.cmd[0] = z

    # the robot's side
    def tcp_pose(self) -> sapien.Pose:
        return sapien.Pose([0.0, 0.0, self.z])

    def arm_qpos(self) -> np.ndarray:
        q = np.zeros(7)
        q[0] = self.z
        return q

    def follow(self, path, settle: int = 0, tol: float = 0.0) -> None:
        for q in list(path) or [self.cmd]:
            self.cmd = np.asarray(q, dtype=np.float64)
            self._step()
        for _ in range(settle):
            self._step()

    def _step(self) -> None:
        self.z = max(self.floor, self.z + self.gain * (self.cmd[0] - self.z))

    # the planner's side
    def plan_pose(self, pose: sapien.Pose, rrt: bool = True, **_) -> np.ndarray:
        q = np.zeros(7)
        q[0] = pose.p[2]
        return np.array([q])

    def fk(self, q) -> sapien.Pose:
        return sapien.Pose([0.0, 0.0, float(q[0])])


@pytest.mark.parametrize("gain", [0.9, 0.15], ids=["brisk-arm", "slow-loaded-arm"])
@pytest.mark.parametrize("surface", [0.0, -0.02, 0.02], ids=["as-expected", "lower", "higher"])
def test_the_lowering_stops_where_the_object_meets_the_surface(gain, surface):
    """Released 10 cm above the release pose: the hand ends within 5 mm of where it met the surface (`surface`
    metres from the release pose), whether the arm keeps up with its command or trails it by 1.7 cm."""
    release = sapien.Pose([0.0, 0.0, 1.0])
    arm = _Arm(1.10, floor=1.0 + surface, follow=gain)
    below = lower_until_contact(arm, arm, release)
    assert abs(arm.z - (1.0 + surface)) < 0.005, (arm.z, below)
    assert below == pytest.approx(-surface, abs=0.005)


def test_with_nothing_under_it_the_hand_goes_guard_below_the_release_pose_and_no_further():
    release = sapien.Pose([0.0, 0.0, 1.0])
    arm = _Arm(1.10, floor=0.0, follow=0.15)
    lower_until_contact(arm, arm, release)
    assert arm.z == pytest.approx(1.0 - GUARD, abs=0.005)
