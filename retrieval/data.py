"""Reader for fetchcarry retrieval datasets (written by the worlds side; this module never imports it).

Layout (schema 1):

    DIR/manifest.json                         {"schema": 1, "kind": "fetchcarry-dataset", "splits": {...}}
    DIR/worlds/<world_id>/world.json          the WorldSpec (entities); read as a plain dict
    DIR/worlds/<world_id>/exploration.json    {"world_id", "images": [ImageRecord...], "seg_ids": {...}}
    DIR/worlds/<world_id>/images/<id>.png     RGB; <id>.seg.png beside it: 16-bit entity indices, 0 = none
    DIR/worlds/<world_id>/instructions.json   {"schema": 1, "instructions": [...]}

Every missing or malformed file raises `DatasetError` naming the file and what is wrong, so a user sees
one line instead of a KeyError deep in training. Files are read lazily, per world.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from plugins.types import MODES, ContractError, ImageRecord, Mode

SCHEMA = 1
KIND = "fetchcarry-dataset"


class DatasetError(ValueError):
    """A dataset file is missing, unreadable or does not follow the layout."""


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise DatasetError(f"{path}: missing") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{path}: not readable JSON ({exc})") from None


def _require(cond: bool, path: Path, what: str) -> None:
    if not cond:
        raise DatasetError(f"{path}: {what}")


@dataclass(frozen=True)
class Instruction:
    """One instruction with its ground truth for both modes."""

    id: str
    instruction: str
    target_id: str
    receptacle_id: str
    target_phrase: str = ""
    receptacle_phrase: str = ""
    target_label_image: str = ""
    receptacle_label_image: str = ""
    target_images: tuple[str, ...] = ()
    receptacle_images: tuple[str, ...] = ()

    def phrase(self, mode: Mode) -> str:
        return self.target_phrase if mode == "target" else self.receptacle_phrase

    def label_image(self, mode: Mode) -> str:
        return self.target_label_image if mode == "target" else self.receptacle_label_image

    def images(self, mode: Mode) -> tuple[str, ...]:
        """Images truly showing the mode's entity (ground truth for Recall@K)."""
        return self.target_images if mode == "target" else self.receptacle_images

    @classmethod
    def from_dict(cls, data: dict[str, Any], path: Path) -> Instruction:
        _require(isinstance(data, dict), path, f"instruction is not an object: {data!r:.80}")
        missing = [k for k in ("id", "instruction", "target_id", "receptacle_id") if k not in data]
        _require(not missing, path, f"instruction {data.get('id', '?')!r} lacks {', '.join(missing)}")
        kw = {k: data[k] for k in cls.__dataclass_fields__ if k in data}
        for k in ("target_images", "receptacle_images"):
            kw[k] = tuple(str(i) for i in kw.get(k, ()))
        return cls(**kw)


@dataclass
class World:
    """One world of a dataset: its exploration images, segmentation ids and instructions."""

    root: Path
    world_id: str
    _cache: dict[str, Any] = field(default_factory=dict, repr=False)

    @cached_property
    def spec(self) -> dict[str, Any]:
        return _read_json(self.root / "world.json")

    @cached_property
    def _exploration(self) -> dict[str, Any]:
        path = self.root / "exploration.json"
        data = _read_json(path)
        _require(isinstance(data, dict) and isinstance(data.get("images"), list), path,
                 "expected {'world_id': ..., 'images': [...]}")
        return data

    @cached_property
    def images(self) -> tuple[ImageRecord, ...]:
        path = self.root / "exploration.json"
        try:
            return tuple(ImageRecord.from_dict(im) for im in self._exploration["images"])
        except ContractError as exc:
            raise DatasetError(f"{path}: bad image record ({exc})") from None

    @cached_property
    def seg_ids(self) -> dict[str, int]:
        return {str(k): int(v) for k, v in self._exploration.get("seg_ids", {}).items()}

    @cached_property
    def instructions(self) -> tuple[Instruction, ...]:
        path = self.root / "instructions.json"
        data = _read_json(path)
        got = data.get("schema") if isinstance(data, dict) else data
        _require(isinstance(data, dict) and got == SCHEMA, path, f"expected schema {SCHEMA}, got {got!r:.40}")
        _require(isinstance(data.get("instructions"), list), path, "'instructions' is not a list")
        return tuple(Instruction.from_dict(d, path) for d in data["instructions"])

    def image_path(self, record: ImageRecord) -> Path:
        return self.root / record.path

    def seg_path(self, record: ImageRecord) -> Path:
        """`meta["seg"]` (relative to the world dir) when the record names it, else `<image>.seg.png`."""
        if isinstance(record.meta.get("seg"), str):
            return self.root / record.meta["seg"]
        p = self.image_path(record)
        return p.with_name(p.name.removesuffix(".png") + ".seg.png")

    def depth_path(self, record: ImageRecord) -> Path:
        """`meta["depth"]` (relative to the world dir) when the record names it, else `<image>.depth.png`."""
        if isinstance(record.meta.get("depth"), str):
            return self.root / record.meta["depth"]
        p = self.image_path(record)
        return p.with_name(p.name.removesuffix(".png") + ".depth.png")

    @cached_property
    def camera(self) -> dict[str, Any]:
        """The exploration's camera block (`width`, `height`, `fov_y`, `intrinsic` 3×3); {} when absent."""
        camera = self._exploration.get("camera", {})
        _require(isinstance(camera, dict), self.root / "exploration.json", "'camera' is not an object")
        return camera

    def load_rgb(self, record: ImageRecord) -> np.ndarray:
        return load_rgb(self.image_path(record))

    def load_seg(self, record: ImageRecord) -> np.ndarray:
        return load_seg(self.seg_path(record))

    def load_depth(self, record: ImageRecord) -> np.ndarray:
        """Depth in metres along the optical axis, float32 H×W (0 = nothing); from the 16-bit mm PNG."""
        return load_depth(self.depth_path(record))


def load_rgb(path: Path | str) -> np.ndarray:
    """An RGB image as uint8 H×W×3 (alpha dropped, grey expanded)."""
    path = Path(path)
    try:
        with Image.open(path) as im:
            return np.asarray(im.convert("RGB"), dtype=np.uint8).copy()
    except FileNotFoundError:
        raise DatasetError(f"{path}: image missing") from None
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path}: not a readable image ({exc})") from None


def _single_channel(path: Path | str, missing: str, unreadable: str, name: str) -> np.ndarray:
    """A one-channel PNG as an array; DatasetError when it is missing, unreadable or multi-channel."""
    path = Path(path)
    try:
        with Image.open(path) as im:
            arr = np.asarray(im)
    except FileNotFoundError:
        raise DatasetError(f"{path}: {missing} missing") from None
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path}: not a readable {unreadable} ({exc})") from None
    _require(arr.ndim == 2, path, f"{name} must be single-channel, got shape {arr.shape}")
    return arr


def load_seg(path: Path | str) -> np.ndarray:
    """A segmentation image as int32 H×W of entity indices (0 = background)."""
    return _single_channel(path, "segmentation", "segmentation image", "segmentation").astype(np.int32)


def load_depth(path: Path | str) -> np.ndarray:
    """A 16-bit depth PNG (millimetres) as float32 metres H×W (0 = nothing)."""
    return _single_channel(path, "depth image", "depth image", "depth").astype(np.float32) / 1000.0


class Dataset:
    """A dataset directory: its manifest and splits, worlds opened on demand."""

    def __init__(self, root: Path | str):
        self.root = Path(root)
        path = self.root / "manifest.json"
        manifest = _read_json(path)
        _require(isinstance(manifest, dict), path, "not an object")
        _require(manifest.get("kind") == KIND, path, f"kind is {manifest.get('kind')!r}, expected {KIND!r}")
        _require(manifest.get("schema") == SCHEMA, path,
                 f"schema {manifest.get('schema')!r} not supported (reader knows {SCHEMA})")
        splits = manifest.get("splits")
        _require(isinstance(splits, dict) and all(isinstance(v, list) for v in splits.values()), path,
                 "'splits' must map split names to lists of world ids")
        self.manifest = manifest
        self.splits: dict[str, list[str]] = {k: [str(w) for w in v] for k, v in splits.items()}
        self._worlds: dict[str, World] = {}

    def split(self, name: str) -> list[str]:
        try:
            return self.splits[name]
        except KeyError:
            raise DatasetError(f"{self.root}: no split {name!r}; splits: {', '.join(self.splits)}") from None

    def world(self, world_id: str) -> World:
        if world_id not in self._worlds:
            root = self.root / "worlds" / world_id
            _require(root.is_dir(), root, "world directory missing")
            self._worlds[world_id] = World(root, world_id)
        return self._worlds[world_id]

    def worlds(self, split: str) -> list[World]:
        return [self.world(w) for w in self.split(split)]


__all__ = ["MODES", "Dataset", "DatasetError", "Instruction", "World", "load_depth", "load_rgb", "load_seg"]
