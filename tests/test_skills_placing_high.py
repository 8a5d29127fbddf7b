"""Leaned releases for a hand too high to point down over a top (skills/perception_placing.py
`leaned_high`): the small kettle held by its knob, for a shelf top at 1.17 m."""

import math

import numpy as np
import pytest

from skills.approach import top_down
from skills.perception_placing import HIGH_HAND, HIGH_TILT, leaned_high

HELD = {"radius": 0.072, "below_tcp": 0.19, "height": 0.176, "tilt": 0.0}


@pytest.mark.parametrize("reach_dir", [0.0, 1.0, -2.5])
def test_a_high_hand_pointing_down_also_leans_away_from_the_shoulder(reach_dir):
    spot = np.array([2.0, 1.0, HIGH_HAND + 0.07])
    shoulder = (spot[0] - 0.6 * math.cos(reach_dir), spot[1] - 0.6 * math.sin(reach_dir))
    [leaned] = leaned_high([top_down(*spot, 0.3)], HELD, shoulder)
    axis = leaned.to_transformation_matrix()[:3, 0]  # the hand's pointing axis (gripper_link x)
    assert math.acos(-axis[2]) == pytest.approx(HIGH_TILT, abs=1e-6)  # leaned that far from straight down
    away = np.array([math.cos(reach_dir), math.sin(reach_dir)])
    assert axis[:2] @ away == pytest.approx(math.sin(HIGH_TILT), abs=1e-6)  # ... all of it away from the shoulder
    assert leaned.p[:2] == pytest.approx(spot[:2])
    assert leaned.p[2] == pytest.approx(spot[2] + HELD["radius"] * math.sin(HIGH_TILT))  # the rim lands, not lower


def test_no_lean_below_the_high_hand_height_or_for_a_leaning_hold():
    assert leaned_high([top_down(2.0, 1.0, HIGH_HAND - 0.01, 0.3)], HELD, (1.4, 1.0)) == []
    assert leaned_high([top_down(2.0, 1.0, HIGH_HAND + 0.1, 0.3, 0.45)], {**HELD, "tilt": 0.45}, (1.4, 1.0)) == []
