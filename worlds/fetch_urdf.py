"""Fetch's URDF for the simulator: ManiSkill's, with the arm's continuous roll joints as limited revolute ones.

Why: SAPIEN loads a URDF `continuous` joint as a PhysX `revolute` joint, whose position PhysX keeps within
(-2*pi, 2*pi]. A roll joint driven past -2*pi reads about +2*pi the next step, and the position drive then
whirls it two turns back at full torque: after a put-down the upper arm's roll read -6.27, then +6.07, while
its target went on to -6.46, and the arm swept a can 2 m off a washing machine. A `revolute`
joint with limits loads as `revolute_unwrapped`, whose position is never wrapped; limits of ROLL_LIMIT either
way leave the joints as free as an episode needs (a few radians of travel). The base's yaw joint stays
continuous: it is driven by velocity, never to a position. The planner has its own copy
(skills/planning_urdf.py).

Cache: `<FETCHCARRY_CACHE or ~/.cache/fetchcarry>/sim/fetch-<key>/fetch.urdf` (key: a hash of the source URDF,
its SRDF, its folder and `VERSION`), mesh paths made absolute, the SRDF copied beside it; written under a temporary name
and renamed into place, so a second process never reads half a file.
"""

from __future__ import annotations

import hashlib
import math
import os
import shutil
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

from plugins.files import cache_root

VERSION = 1
ROLL_JOINTS = ("upperarm_roll_joint", "forearm_roll_joint", "wrist_roll_joint")
ROLL_LIMIT = 6 * math.pi  # radians either way (three turns)


def source_urdf() -> Path:
    from mani_skill import PACKAGE_ASSET_DIR

    return Path(PACKAGE_ASSET_DIR) / "robots" / "fetch" / "fetch.urdf"


def sim_cache() -> Path:
    return cache_root() / "sim"


def unwrapped_roll_urdf(text: str, mesh_dir: Path) -> str:
    """`text` (a URDF) with ROLL_JOINTS turned from continuous into revolute joints limited to +-ROLL_LIMIT
    and every mesh filename resolved against `mesh_dir`."""
    root = ET.fromstring(text)
    for joint in root.iter("joint"):
        if joint.get("name") in ROLL_JOINTS and joint.get("type") == "continuous":
            joint.set("type", "revolute")
            limit = joint.find("limit")
            if limit is None:
                limit = ET.SubElement(joint, "limit", effort="10", velocity="1")
            limit.set("lower", f"{-ROLL_LIMIT:.6f}")
            limit.set("upper", f"{ROLL_LIMIT:.6f}")
    for mesh in root.iter("mesh"):
        name = mesh.get("filename", "")
        if name and not os.path.isabs(name) and "://" not in name:
            mesh.set("filename", str(mesh_dir / name))
    return ET.tostring(root, encoding="unicode")


def sim_urdf(cache: Path | None = None, urdf: Path | None = None) -> Path:
    """Path of the simulator's Fetch URDF (its SRDF beside it), written on first use."""
    urdf = urdf or source_urdf()
    srdf = urdf.with_suffix(".srdf")
    # the source's folder too: the copy names its meshes by absolute path
    h = hashlib.sha256(f"v{VERSION} {ROLL_JOINTS} {ROLL_LIMIT} {urdf.resolve().parent}".encode())
    h.update(urdf.read_bytes())
    if srdf.is_file():
        h.update(srdf.read_bytes())
    root = cache or sim_cache()
    folder = root / f"fetch-{h.hexdigest()[:16]}"
    out = folder / "fetch.urdf"
    if out.is_file():
        return out
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".fetch-", dir=root))
    try:
        (tmp / "fetch.urdf").write_text(unwrapped_roll_urdf(urdf.read_text(), urdf.parent))
        if srdf.is_file():
            shutil.copyfile(srdf, tmp / "fetch.srdf")
        try:
            tmp.rename(folder)
        except OSError:  # another process renamed its copy into place first: the same content
            if not out.is_file():
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out
