"""On-disk feature cache keyed by (image content hash, encoder version).

Feature extraction (≈23–30 images/s on 2 cores) dominates retrieval cost, so features are stored once per
image and encoder. The key is the sha256 of the decoded pixels (plus the mask for the overlay stream,
see `content_key` of each encoder) and the encoder's `version` string, so a changed image or a changed
encoder (weights, input size, preprocessing) never reuses a stale entry. One safetensors file per entry,
written to a temporary file in the same directory and renamed into place (atomic on POSIX), so a crash
leaves either the old entry or the new one, never half a file. Unreadable entries count as misses.

Layout: ROOT/<version slug>-<version hash>/<key[:2]>/<key>.safetensors, the full version string stored
in each file's metadata and checked on read.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from safetensors import SafetensorError, safe_open
from safetensors.numpy import save_file

from plugins.files import atomic_write
from retrieval.encoders.base import ImageEncoder


def _version_dir(version: str) -> str:
    slug = re.sub(r"[^A-Za-z0-9._-]+", "_", version)[:80]
    return f"{slug}-{hashlib.sha256(version.encode()).hexdigest()[:10]}"


class FeatureCache:
    def __init__(self, root: Path | str):
        self.root = Path(root)
        self.hits = 0
        self.misses = 0
        self.skipped = 0  # computed entries not stored (an encoder said the image failed)
        self.pack_hits = 0  # worlds served whole from a pack (retrieval.packs)

    def path(self, key: str, version: str) -> Path:
        if not re.fullmatch(r"[0-9a-f]{16,128}", key):
            raise ValueError(f"cache key must be a hex digest, got {key!r}")
        return self.root / _version_dir(version) / key[:2] / f"{key}.safetensors"

    def get(self, key: str, version: str) -> dict[str, np.ndarray] | None:
        path = self.path(key, version)
        try:
            with safe_open(str(path), framework="numpy") as f:
                if (f.metadata() or {}).get("version") != version:
                    return None
                return {name: f.get_tensor(name) for name in f.keys()}
        except (FileNotFoundError, SafetensorError, OSError, ValueError):
            return None

    def put(self, key: str, version: str, arrays: dict[str, np.ndarray]) -> None:
        atomic_write(self.path(key, version), lambda tmp: save_file(
            {k: np.ascontiguousarray(v) for k, v in arrays.items()}, str(tmp),
            metadata={"version": version, "key": key}))


CHUNK = 32  # images keyed and computed together: encoders may memoise per-image work (a segmentation)
# between `content_key` and `features` for about this many images


def cached_features(encoder: ImageEncoder, images: Sequence[np.ndarray], cache: FeatureCache | None,
                    paths: Sequence[Path | None] | None = None) -> dict[str, np.ndarray]:
    """`encoder.features(images, paths)`, served from `cache` where possible; misses are computed in
    batched calls of at most `CHUNK` images and stored. Without a cache, a plain call.

    An encoder whose work can fail per image (one that asks a remote model) adds "ok" [N, 1]: an entry
    with ok 0 is returned but not stored, so a later call computes it again; "ok" itself is not returned."""
    paths = list(paths) if paths is not None else [None] * len(images)
    if cache is None:
        return _without_ok(encoder.features(images, paths))
    found: list[dict[str, np.ndarray]] = []
    for start in range(0, len(images), CHUNK):
        found.extend(_cached_chunk(encoder, images[start:start + CHUNK], paths[start:start + CHUNK], cache))
    if not found:
        return _without_ok(encoder.features([], []))
    names = found[0].keys()
    return {name: np.stack([f[name] for f in found]).astype(np.float32, copy=False) for name in names}


def _without_ok(features: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {k: v for k, v in features.items() if k != "ok"}


def _cached_chunk(encoder: ImageEncoder, images: Sequence[np.ndarray], paths: list[Path | None],
                  cache: FeatureCache) -> list[dict[str, np.ndarray]]:
    keys = [encoder.content_key(im, p) for im, p in zip(images, paths, strict=True)]
    found: list[dict[str, np.ndarray] | None] = [cache.get(k, encoder.version) for k in keys]
    todo = [i for i, f in enumerate(found) if f is None]
    cache.hits += len(images) - len(todo)
    cache.misses += len(todo)
    if todo:
        fresh = dict(encoder.features([images[i] for i in todo], [paths[i] for i in todo]))
        ok = fresh.pop("ok", None)
        for n, i in enumerate(todo):
            entry = {name: arr[n] for name, arr in fresh.items()}
            if ok is None or float(np.asarray(ok[n]).min()) > 0:
                cache.put(keys[i], encoder.version, entry)
            else:
                cache.skipped += 1
            found[i] = entry
    return found  # type: ignore[return-value]
