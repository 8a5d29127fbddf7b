"""Which failed drives to a stand-off the placer still places from (skills/perception_placing.py)."""

import pytest

from skills.perception_placing import SHORT_M, SHORT_RAD, stopped_near


@pytest.mark.parametrize("approach, near", [
    ({"final_error_m": 0.199, "final_yaw_error": 0.028}, True),  # run T's corner shelf
    ({"final_error_m": SHORT_M + 0.01, "final_yaw_error": 0.0}, False),  # too far to reach from
    ({"final_error_m": 0.1, "final_yaw_error": SHORT_RAD + 0.1}, False),  # facing elsewhere
    ({"plan_s": 0.01}, False),  # no drive at all (no path on the grid)
    (None, False),  # no approach (no further place to stand)
])
def test_a_base_stopped_a_little_short_places_from_where_it_is(approach, near):
    assert stopped_near(approach) is near
