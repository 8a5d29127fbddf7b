"""The judge's lowest point of a collision shape (`worlds.shapes.lowest_z`), against densely sampled surfaces:
round shapes turned any way must be exact, not bounded by their boxes (a rolled ball resting on a top had a
box corner 2.4 cm below it and was scored as not resting)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from worlds.shapes import _box_corners, lowest_z

TURNS = [Rotation.from_euler("xyz", angles).as_matrix() for angles in
         ((0.0, 0.0, 0.0), (0.6, 0.9, 0.2), (np.pi / 4, np.arctan(1 / np.sqrt(2)), 0.0), (0.0, np.pi / 2, 0.0))]


def _frame(rot: np.ndarray, centre_z: float = 0.9) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = rot, (0.3, -0.2, centre_z)
    return m


def _sampled_low(m: np.ndarray, local: np.ndarray) -> float:
    return float((local @ m[:3, :3].T + m[:3, 3])[:, 2].min())


def _sphere_points(r: float, n: int = 20000) -> np.ndarray:
    v = np.random.default_rng(0).normal(size=(n, 3))
    return r * v / np.linalg.norm(v, axis=1, keepdims=True)


@pytest.mark.parametrize("rot", TURNS)
def test_a_turned_sphere_sits_its_radius_below_its_centre(rot):
    m = _frame(rot)
    assert lowest_z("sphere", m, 0.035) == pytest.approx(0.9 - 0.035)
    # its bounding box, turned, dips lower: what the judge used to read
    box = lowest_z("points", m, points=_box_corners((0.035, 0.035, 0.035)))
    assert box <= lowest_z("sphere", m, 0.035) + 1e-12


@pytest.mark.parametrize("rot", TURNS)
@pytest.mark.parametrize("kind", ["cylinder", "capsule"])
def test_a_turned_cylinder_or_capsule_matches_its_sampled_surface(rot, kind):
    r, hl = 0.04, 0.09
    a = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    ring = np.stack([np.zeros_like(a), r * np.cos(a), r * np.sin(a)], 1)
    if kind == "cylinder":
        surface = np.concatenate([ring + (hl, 0, 0), ring - (hl, 0, 0)])  # the end rims hold the lowest point
    else:
        ball = _sphere_points(r)
        surface = np.concatenate([ball + (hl, 0, 0), ball - (hl, 0, 0)])
    m = _frame(rot)
    assert lowest_z(kind, m, r, hl) == pytest.approx(_sampled_low(m, surface), abs=2e-4)


def test_box_corners_and_unknown_kinds():
    m = _frame(TURNS[1])
    corners = _box_corners((0.1, 0.05, 0.02))
    assert lowest_z("points", m, points=corners) == pytest.approx(_sampled_low(m, corners))
    with pytest.raises(ValueError, match="unknown shape kind"):
        lowest_z("torus", m, 0.1)
