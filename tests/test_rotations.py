"""plugins.rotations: the one angle wrap and the one set of quaternion helpers (w, x, y, z)."""

from __future__ import annotations

import math
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from plugins.rotations import matrix_to_quat, quat_to_matrix, wrap_angle, yaw_quat

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("a", [0.0, 0.5, -0.5, 3.0, -3.0, 7.0, -7.0, 100.0, -math.pi, math.pi - 1e-9])
def test_wrap_angle_is_the_same_turn_within_minus_pi_to_pi(a):
    w = wrap_angle(a)
    assert -math.pi <= w < math.pi
    assert math.cos(w) == pytest.approx(math.cos(a)) and math.sin(w) == pytest.approx(math.sin(a))
    # the two other spellings it replaced agree away from the +-pi seam
    assert w == pytest.approx(math.remainder(a, 2 * math.pi), abs=1e-12)
    assert w == pytest.approx(math.atan2(math.sin(a), math.cos(a)), abs=1e-12)


def test_wrap_angle_takes_arrays_and_maps_pi_to_minus_pi():
    a = np.array([math.pi, -math.pi, 2 * math.pi, 0.25])
    assert np.allclose(wrap_angle(a), [-math.pi, -math.pi, 0.0, 0.25])


def test_yaw_quat_matrix_and_back():
    yaw = 0.7
    m = quat_to_matrix(yaw_quat(yaw))
    c, s = math.cos(yaw), math.sin(yaw)
    assert np.allclose(m, [[c, -s, 0], [s, c, 0], [0, 0, 1]])
    assert np.allclose(matrix_to_quat(m), yaw_quat(yaw))
    assert np.allclose(quat_to_matrix([2.0, 0.0, 0.0, 0.0]), np.eye(3))  # normalised first
    assert np.allclose(quat_to_matrix([0.0, 0.0, 0.0, 0.0]), np.eye(3))


def test_no_other_wrap_or_quaternion_formula_in_the_packages():
    """The inline spellings this module replaced do not come back (grep of the tracked package sources)."""
    spellings = re.compile(r"def wrap\b|def _wrap\b|% \(2 \* (np\.|math\.)?pi\)|atan2\((np\.|math\.)?sin\("
                           r"|remainder\([^)]*, 2 \* (math\.)?pi\)|1 - 2 \* \(y \* y \+ z \* z\)")
    files = subprocess.run(["git", "ls-files", "*.py"], cwd=ROOT, capture_output=True, text=True).stdout.split()
    if not files:
        pytest.skip("not a git checkout")
    found = [f"{f}:{n}" for f in files if not f.startswith("tests/") and f != "plugins/rotations.py"
             for n, line in enumerate((ROOT / f).read_text().splitlines(), 1) if spellings.search(line)]
    assert found == []
