"""Per-world feature packs: every image feature of one world in one file, for fast training loads.

Why: the per-image cache is keyed by decoded pixels, so serving a world from it means decoding each
image's PNGs (RGB, and the mask for the region and overlay streams) only to compute the key: about 13 ms
per image, 446 s for the 33,000 images of 200 homes and roughly half an hour for 700. A dataset's image files
do not change once a world is complete, so a pack is keyed instead by what `stat` says about them (name,
size, modification time of each RGB / segmentation / depth file, in gallery order) and by the featurizer's
encoder versions. Rebuilding a world or changing an encoder makes its pack stale; a stale or unreadable
pack is ignored and rewritten from the per-image cache, which stays the source of truth (and is what a
retriever uses at run time, where images do not come from a dataset).

Layout: CACHE_ROOT/packs/<versions hash>/<world_id>.safetensors, the stamp and versions in its metadata,
arrays in float16 like the per-image cache (the features are float16 there, so nothing is lost; a pack
read back is float32, as `cached_features` returns); written to a temporary file and renamed into place,
so a killed run leaves no half pack.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np
from safetensors import SafetensorError, safe_open
from safetensors.numpy import save_file

from plugins.files import atomic_write

PACK_VERSION = 1


def _stat(path: Path) -> list[int]:
    try:
        s = path.stat()
    except OSError:
        return [-1, -1]
    return [s.st_size, s.st_mtime_ns]


def world_stamp(world) -> str:
    """Digest of the world's gallery as the file system has it (order, names, sizes, mtimes)."""
    rows = [[r.image_id, _stat(world.image_path(r)), _stat(world.seg_path(r)), _stat(world.depth_path(r))]
            for r in world.images]
    return hashlib.sha256(json.dumps(rows).encode()).hexdigest()


def pack_path(featurizer, world) -> Path | None:
    """Where `world`'s pack lives for this featurizer; None when the featurizer has no cache."""
    if featurizer.cache is None:
        return None
    versions = json.dumps({"pack": PACK_VERSION, **featurizer.versions()}, sort_keys=True)
    digest = hashlib.sha256(versions.encode()).hexdigest()[:16]
    return Path(featurizer.cache.root) / "packs" / digest / f"{world.world_id}.safetensors"


def _read(path: Path, stamp: str) -> dict[str, np.ndarray] | None:
    try:
        with safe_open(str(path), framework="numpy") as f:
            if (f.metadata() or {}).get("stamp") != stamp:
                return None
            # float32, as `cached_features` returns (stored as float16, as the per-image cache stores it)
            return {name: f.get_tensor(name).astype(np.float32, copy=False) for name in f.keys()}
    except (FileNotFoundError, SafetensorError, OSError, ValueError):
        return None


def _write(path: Path, arrays: dict[str, np.ndarray], metadata: dict[str, str]) -> None:
    atomic_write(path, lambda tmp: save_file(
        {k: np.ascontiguousarray(v.astype(np.float16) if v.dtype == np.float32 else v) for k, v in arrays.items()},
        str(tmp), metadata=metadata))


def world_features(featurizer, world) -> dict[str, np.ndarray]:
    """`featurizer.image_features` of every image of `world`, in `world.images` order, through its pack.

    A world whose features are not all cacheable (an encoder said an image failed, e.g. a remote
    captioner that timed out) is not packed, so the failure is retried next time as the cache would."""
    records = list(world.images)
    path = pack_path(featurizer, world)
    stamp = world_stamp(world) if path is not None else ""
    if path is not None:
        found = _read(path, stamp)
        if found is not None and all(len(a) == len(records) for a in found.values()):
            featurizer.cache.pack_hits += 1
            return found
    skipped = featurizer.cache.skipped if featurizer.cache is not None else 0
    feats = featurizer.image_features([world.load_rgb(r) for r in records], [world.image_path(r) for r in records])
    if path is not None and records and featurizer.cache.skipped == skipped:
        meta: dict[str, Any] = {"stamp": stamp, "world_id": world.world_id, "images": str(len(records)),
                                "versions": json.dumps(featurizer.versions(), sort_keys=True)}
        _write(path, feats, meta)
    return feats
