"""Angles and quaternions, in the conventions of the poses fetchcarry passes around.

Conventions: angles in radians, counter-clockwise about world +z; quaternions (w, x, y, z), as SAPIEN's
`Pose.q` and `plugins.types` / `plugins.roles.mapping` carry them.

Why one module: the project had two `wrap` functions and eight inline wraps written three ways (a modulo,
`math.remainder`, `atan2(sin, cos)`), and three copies of the quaternion-to-matrix formula. It lives in
`plugins/` because retrieval (which never imports worlds/ or skills/) needs a quaternion too, and every
package already imports plugins/. Plain numpy and math only: no simulator.
"""

from __future__ import annotations

import math

import numpy as np


def wrap_angle(a):
    """`a` (a float or a numpy array) turned by whole turns into [-pi, pi)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    """The quaternion of a turn by `yaw` about +z."""
    return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))


def quat_to_matrix(q) -> np.ndarray:
    """The 3x3 rotation matrix of quaternion `q`, normalised first (a zero quaternion reads as no turn)."""
    w, x, y, z = (float(v) for v in q)
    n = math.sqrt(w * w + x * x + y * y + z * z) or 1.0
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def matrix_to_quat(m) -> np.ndarray:
    """The quaternion of the 3x3 rotation matrix `m` (transforms3d's `mat2quat`: w >= 0)."""
    from transforms3d.quaternions import mat2quat

    return mat2quat(np.asarray(m, dtype=np.float64))
