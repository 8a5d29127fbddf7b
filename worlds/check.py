"""The perceptual check of a dataset: can a robot's features tell the attributes that instructions name?

Instructions refer to objects and furniture by category (kind), colour, material and size. A referring
expression is only fair if those attributes can be seen in the images. This check measures that with
ground-truth crops (scoring-only use of the segmentation; a dataset quality check, not a retriever):

1. crops: for each split image and each entity visible with >= `min_pixels` pixels in its label image
   (`images/<id>.seg.png`, labels -> entities by `seg_ids` in exploration.json), the entity's padded box;
   at most `max_crops_per_split` per split and entity group, drawn at random (seeded) from all candidates;
2. features a robot has: `appearance` = frozen EfficientNet-Lite0 (ImageNet) of the square crop at
   `crop_size`², background outside the mask set to grey when `masked`; `colour` = Lab and HSV statistics
   of the entity's pixels plus a 4×4×4 RGB histogram; `size` = metric width / height / area from the
   mask's extent and median depth (pixel extent × depth / focal), the mask's pixel area and the depth;
3. probes: multinomial logistic regression (standardised features, class-balanced cross-entropy, L2
   chosen on held-out train worlds) per attribute slot, trained on the train split's crops and scored
   on the test split's crops by balanced accuracy (mean per-value recall over the values the test split
   shows), per feature group alone and all together. A slot or value is `usable` at >= `USABLE`.

Also: label-image pixel counts, instruction counts, vocabulary, mean length and the manifest's oracles.
The reader is `retrieval.data` (the layout's one reader); `CheckError` is what a user can cause.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from retrieval.data import Dataset, DatasetError, World
from retrieval.encoders.base import torch_threads
from worlds.instructions import OBJECT_MIN_PIXELS, RECEPTACLE_MIN_PIXELS

USABLE = 0.9  # balanced accuracy (or per-value recall) at which a slot / value may be used in instructions
WORD = re.compile(r"[a-z]+")
FEATURE_GROUPS = ("appearance", "colour", "size")
# entity group -> (world.json list, attribute slots read from each entry, label-image threshold)
GROUPS: dict[str, tuple[str, tuple[str, ...], int]] = {
    "objects": ("objects", ("category", "colour", "material", "size"), OBJECT_MIN_PIXELS),
    "receptacles": ("receptacles", ("kind", "colour", "material", "size"), RECEPTACLE_MIN_PIXELS),
}
GREY = (124, 116, 104)  # ImageNet mean: what the encoder sees outside a masked entity


class CheckError(ValueError):
    """The folder cannot be checked (missing, not a dataset, an empty split, an unreadable file)."""


@dataclass(frozen=True)
class CheckConfig:
    max_crops_per_split: int = 2000  # per entity group; ≈ 1 min of EfficientNet at 96² on one core
    crop_size: int = 96
    pad: float = 0.15  # box padding, fraction of its longer side (at least 2 px)
    masked: bool = True
    groups: tuple[str, ...] = ("objects", "receptacles")
    weight_decays: tuple[float, ...] = (1e-5, 1e-4, 1e-3, 1e-2)  # on 1/sqrt(width)-scaled blocks
    appearance_dims: int = 128  # PCA of the 1280-d encoder output, fitted on the train crops
    seed: int = 0
    threads: int = 1
    batch_size: int = 64


@dataclass
class Crops:
    """One split's crops of one entity group: features per group and attribute labels per slot."""

    features: dict[str, np.ndarray]
    labels: dict[str, list[str]]
    worlds: list[str]

    def __len__(self) -> int:
        return len(self.worlds)


# ---------------------------------------------------------------------------------------------- reading


def open_dataset(path: str | Path) -> Dataset:
    path = Path(path)
    if not path.exists():
        raise CheckError(f"{path} does not exist")
    if not path.is_dir():
        raise CheckError(f"{path} is not a folder")
    if not (path / "manifest.json").is_file():
        raise CheckError(f"{path} is not a dataset (no manifest.json)")
    try:
        ds = Dataset(path)
    except DatasetError as exc:
        raise CheckError(str(exc)) from None
    for name in ("train", "test"):
        if not ds.splits.get(name):
            raise CheckError(f"{path}: the {name} split is empty")
    for wid in {w for ws in ds.splits.values() for w in ws}:
        root = path / "worlds" / wid
        if not root.is_dir():
            raise CheckError(f"{root}: world directory missing")
        if not (root / ".complete").is_file():
            raise CheckError(f"{root}: world {wid} is incomplete (no .complete)")
    return ds


def _attributes(world: World, list_name: str, slots: tuple[str, ...]) -> dict[str, dict[str, str]]:
    spec = world.spec
    path = world.root / "world.json"
    entries = spec.get(list_name, []) if isinstance(spec, dict) else None
    if not isinstance(entries, list):
        raise DatasetError(f"{path}: '{list_name}' is not a list")
    out = {}
    for e in entries:
        missing = [s for s in ("id", *slots) if not isinstance(e, dict) or s not in e]
        if missing:
            raise DatasetError(f"{path}: an entry of '{list_name}' lacks {', '.join(missing)}")
        out[str(e["id"])] = {s: str(e[s]) for s in slots}
    return out


def _candidates(ds: Dataset, split: str, group: str) -> list[tuple[World, int, str]]:
    """(world, image index, entity id) for every entity of the group visible enough, from the counts."""
    list_name, slots, threshold = GROUPS[group]
    out = []
    for world in ds.worlds(split):
        attrs = _attributes(world, list_name, slots)
        for i, rec in enumerate(world.images):
            for eid, n in sorted(rec.visible.items()):
                if eid in attrs and n >= threshold:
                    out.append((world, i, eid))
    return out


# ---------------------------------------------------------------------------------------------- features


def _srgb_to_lab(rgb: np.ndarray) -> np.ndarray:
    """[N, 3] uint8 sRGB -> CIE Lab (D65)."""
    c = rgb.astype(np.float64) / 255.0
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    m = np.array([[0.4124564, 0.3575761, 0.1804375], [0.2126729, 0.7151522, 0.0721750],
                  [0.0193339, 0.1191920, 0.9503041]])
    xyz = lin @ m.T / np.array([0.95047, 1.0, 1.08883])
    f = np.where(xyz > (6 / 29) ** 3, np.cbrt(xyz), xyz / (3 * (6 / 29) ** 2) + 4 / 29)
    return np.stack([116 * f[:, 1] - 16, 500 * (f[:, 0] - f[:, 1]), 200 * (f[:, 1] - f[:, 2])], axis=1)


def _hsv(rgb: np.ndarray) -> np.ndarray:
    """[N, 3] uint8 -> [N, 3] (hue in radians, saturation, value in [0, 1])."""
    c = rgb.astype(np.float64) / 255.0
    mx, mn = c.max(axis=1), c.min(axis=1)
    d = mx - mn
    r, g, b = c[:, 0], c[:, 1], c[:, 2]
    safe = np.where(d > 0, d, 1.0)
    h = np.where(mx == r, ((g - b) / safe) % 6, np.where(mx == g, (b - r) / safe + 2, (r - g) / safe + 4))
    h = np.where(d > 0, h, 0.0) * (math.pi / 3)
    s = np.where(mx > 0, d / np.where(mx > 0, mx, 1.0), 0.0)
    return np.stack([h, s, mx], axis=1)


def colour_features(pixels: np.ndarray) -> np.ndarray:
    """Masked colour statistics of an entity's pixels ([N, 3] uint8): Lab mean / std (6), saturation-
    weighted hue as cos / sin (2), saturation and value mean / std (4), 4×4×4 RGB histogram (64)."""
    lab = _srgb_to_lab(pixels)
    hsv = _hsv(pixels)
    w = hsv[:, 1] + 1e-6
    hue = [np.average(np.cos(hsv[:, 0]), weights=w), np.average(np.sin(hsv[:, 0]), weights=w)]
    bins = (pixels.astype(np.int64) // 64) @ np.array([16, 4, 1])
    hist = np.bincount(bins, minlength=64) / len(pixels)
    return np.concatenate([lab.mean(0), lab.std(0), hue, hsv[:, 1:].mean(0), hsv[:, 1:].std(0), hist])


def size_features(mask: np.ndarray, depth: np.ndarray | None, fx: float, fy: float) -> np.ndarray:
    """log metric width, height, area (m, m²) from the mask's extent at its median depth, log pixel area,
    log depth, log aspect. Without depth the metric terms are 0 (the pixel terms remain)."""
    ys, xs = np.nonzero(mask)
    w_px, h_px, area = xs.max() - xs.min() + 1, ys.max() - ys.min() + 1, len(xs)
    d = depth[ys, xs] if depth is not None else np.zeros(0)
    d = d[d > 0]
    z = float(np.median(d)) if len(d) else 0.0
    if z > 0:
        metric = [math.log(w_px * z / fx), math.log(h_px * z / fy), math.log(area * z * z / (fx * fy)),
                  math.log(z)]
    else:
        metric = [0.0, 0.0, 0.0, 0.0]
    return np.array([*metric, math.log(area), math.log(w_px / h_px)])


def square_crop(rgb: np.ndarray, mask: np.ndarray, pad: float, masked: bool) -> np.ndarray:
    """The entity's box padded and made square (out-of-image parts grey), background grey if `masked`."""
    ys, xs = np.nonzero(mask)
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    side = max(y1 - y0, x1 - x0)
    side = int(side + 2 * max(2, round(pad * side)))
    cy, cx = (y0 + y1) // 2, (x0 + x1) // 2
    top, left = cy - side // 2, cx - side // 2
    out = np.empty((side, side, 3), np.uint8)
    out[:] = GREY
    h, w = mask.shape
    sy0, sy1, sx0, sx1 = max(top, 0), min(top + side, h), max(left, 0), min(left + side, w)
    patch = rgb[sy0:sy1, sx0:sx1].copy()
    if masked:
        patch[~mask[sy0:sy1, sx0:sx1]] = GREY
    out[sy0 - top:sy1 - top, sx0 - left:sx1 - left] = patch
    return out


def _focal(world: World, shape: tuple[int, int]) -> tuple[float, float]:
    cam = world.camera
    k = cam.get("intrinsic")
    if k is not None:
        try:
            return float(k[0][0]), float(k[1][1])
        except (TypeError, IndexError, ValueError):
            raise DatasetError(f"{world.root / 'exploration.json'}: camera intrinsic is not 3×3") from None
    if "fov_y" in cam:
        f = shape[0] / 2 / math.tan(float(cam["fov_y"]) / 2)
        return f, f
    raise DatasetError(f"{world.root / 'exploration.json'}: no camera intrinsic or fov_y")


def collect_crops(ds: Dataset, split: str, group: str, config: CheckConfig, encoder,
                  progress: Callable[[str], None] | None = None,
                  candidates: list[tuple[World, int, str]] | None = None) -> Crops:
    """Sample, crop and featurise one split's entities of one group (appearance batched through
    `encoder`, an object with `encode_images`; None leaves the appearance group out)."""
    list_name, slots, _ = GROUPS[group]
    cands = _candidates(ds, split, group) if candidates is None else candidates
    rng = np.random.default_rng([config.seed, len(split), sum(map(ord, split + group))])
    if len(cands) > config.max_crops_per_split:
        keep = np.sort(rng.choice(len(cands), config.max_crops_per_split, replace=False))
        cands = [cands[i] for i in keep]
    by_image: dict[tuple[str, int], list[str]] = {}
    worlds: dict[str, World] = {}
    for world, i, eid in cands:
        by_image.setdefault((world.world_id, i), []).append(eid)
        worlds[world.world_id] = world
    crops, colour, size, labels, world_of = [], [], [], {s: [] for s in slots}, []
    attrs = {wid: _attributes(w, list_name, slots) for wid, w in worlds.items()}
    for (wid, i), eids in by_image.items():
        world = worlds[wid]
        rec = world.images[i]
        rgb, seg = world.load_rgb(rec), world.load_seg(rec)
        depth_path = world.depth_path(rec)
        depth = world.load_depth(rec) if depth_path.is_file() or "depth" in rec.meta else None
        if seg.shape != rgb.shape[:2] or (depth is not None and depth.shape != seg.shape):
            raise DatasetError(f"{world.image_path(rec)}: image, segmentation and depth sizes differ")
        fx, fy = _focal(world, seg.shape)
        for eid in eids:
            label = world.seg_ids.get(eid)
            if label is None:
                raise DatasetError(f"{world.root / 'exploration.json'}: seg_ids lacks {eid}")
            mask = seg == label
            if not mask.any():  # the counts said visible, the label image disagrees: skip, do not guess
                continue
            crops.append(square_crop(rgb, mask, config.pad, config.masked))
            colour.append(colour_features(rgb[mask]))
            size.append(size_features(mask, depth, fx, fy))
            for s in slots:
                labels[s].append(attrs[wid][eid][s])
            world_of.append(wid)
    if progress:
        progress(f"encoding {len(crops)} {split} crops of {group}")
    features = {"colour": np.array(colour, np.float32).reshape(len(crops), -1),
                "size": np.array(size, np.float32).reshape(len(crops), -1)}
    if encoder is not None:
        features["appearance"] = (np.asarray(encoder.encode_images(crops), np.float32) if crops
                                  else np.zeros((0, encoder.dim), np.float32))
    return Crops(features, labels, world_of)


# ---------------------------------------------------------------------------------------------- probes


def _standardise(train: np.ndarray, *others: np.ndarray, scale: np.ndarray) -> list[np.ndarray]:
    """Zero mean, unit variance per column on `train`, then times `scale` (per column)."""
    mu, sd = train.mean(0), train.std(0)
    sd = np.where(sd > 1e-6, sd, 1.0) / scale
    return [(x - mu) / sd for x in (train, *others)]


def _design(crops: Crops, groups: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Features of `groups` side by side and a column scale of 1/sqrt(block width): each group then has
    the same total variance, so the 1280 appearance columns do not drown 6 size columns under one L2."""
    x = np.concatenate([crops.features[g] for g in groups], axis=1)
    scale = np.concatenate([np.full(crops.features[g].shape[1], crops.features[g].shape[1] ** -0.5)
                            for g in groups])
    return x, scale


def fit_probe(x: np.ndarray, y: np.ndarray, n_classes: int, weight_decay: float, max_iter: int = 100,
              threads: int | None = 1):
    """Multinomial logistic regression: class-balanced cross-entropy + weight_decay·‖W‖², full-batch
    L-BFGS on standardised features. Returns a function from features to predicted class indices."""
    xt, yt = torch.from_numpy(x.astype(np.float32)), torch.from_numpy(y.astype(np.int64))
    counts = torch.bincount(yt, minlength=n_classes).float()
    weights = torch.where(counts > 0, counts.sum() / (n_classes * counts.clamp(min=1)), torch.zeros(()))
    w = torch.zeros(x.shape[1], n_classes, requires_grad=True)
    b = torch.zeros(n_classes, requires_grad=True)
    opt = torch.optim.LBFGS([w, b], lr=1.0, max_iter=max_iter, line_search_fn="strong_wolfe")

    def closure():
        opt.zero_grad()
        loss = torch.nn.functional.cross_entropy(xt @ w + b, yt, weight=weights) + weight_decay * (w * w).sum()
        loss.backward()
        return loss

    with torch_threads(threads):
        opt.step(closure)
    w_, b_ = w.detach(), b.detach()

    def predict(z: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return (torch.from_numpy(z.astype(np.float32)) @ w_ + b_).argmax(1).numpy()

    return predict


def per_value_recall(truth: list[str], pred: list[str]) -> dict[str, float]:
    out = {}
    for v in sorted(set(truth)):
        hits = [p == v for t, p in zip(truth, pred, strict=True) if t == v]
        out[v] = sum(hits) / len(hits)
    return out


def _inner_split(worlds: list[str], seed: int) -> np.ndarray:
    """Held-out mask over train crops for choosing the weight decay: about a fifth of the train worlds
    (a fifth of the crops at random when there is a single world)."""
    names = sorted(set(worlds))
    rng = np.random.default_rng(seed)
    if len(names) >= 2:
        held = set(rng.choice(names, max(1, round(len(names) / 5)), replace=False).tolist())
        return np.array([w in held for w in worlds])
    return rng.random(len(worlds)) < 0.2


def probe_slot(train: Crops, test: Crops, slot: str, groups: tuple[str, ...], config: CheckConfig) -> dict:
    """Balanced accuracy on the test crops of a probe trained on the train crops, from `groups` features."""
    values = sorted(set(train.labels[slot]))
    index = {v: i for i, v in enumerate(values)}
    y = np.array([index[v] for v in train.labels[slot]])
    x_tr, scale = _design(train, groups)
    x_te, _ = _design(test, groups)
    if len(values) < 2:  # one value in train: the probe can only say it
        pred = [values[0]] * len(test)
    else:
        held = _inner_split(train.worlds, config.seed)
        decay = config.weight_decays[0]
        if len(config.weight_decays) > 1 and held.any() and (~held).any():
            a, b = _standardise(x_tr[~held], x_tr[held], scale=scale)
            truth = [train.labels[slot][i] for i in np.nonzero(held)[0]]
            best = -1.0
            for wd in config.weight_decays:
                guess = [values[k] for k in fit_probe(a, y[~held], len(values), wd, threads=config.threads)(b)]
                score = float(np.mean(list(per_value_recall(truth, guess).values())))
                if score > best + 1e-9:
                    best, decay = score, wd
        a, b = _standardise(x_tr, x_te, scale=scale)
        pred = [values[k] for k in fit_probe(a, y, len(values), decay, threads=config.threads)(b)]
    recall = per_value_recall(test.labels[slot], pred)
    return {"balanced_accuracy": float(np.mean(list(recall.values()))), "values": recall}


def _pca(train: np.ndarray, test: np.ndarray, dims: int) -> tuple[np.ndarray, np.ndarray]:
    """Project both on the train crops' top `dims` principal components (fewer columns: faster, steadier
    probes; 128 keep most of the variance of EfficientNet's pooled features)."""
    mu = train.mean(0)
    _, _, vt = np.linalg.svd(train - mu, full_matrices=False)
    basis = vt[:dims].T
    return ((train - mu) @ basis).astype(np.float32), ((test - mu) @ basis).astype(np.float32)


def _given(crops: Crops, slot: str, values: list[str], group: str) -> np.ndarray:
    """`group`'s features crossed with the one-hot of the true `slot` value (plus the one-hot): what a
    linear probe needs to judge "large for a mug" rather than "large" (scoring-only use of the truth)."""
    onehot = np.array([[float(v == u) for u in values] for v in crops.labels[slot]], np.float32)
    onehot = onehot.reshape(len(crops), len(values))
    crossed = (onehot[:, :, None] * crops.features[group][:, None, :]).reshape(len(crops), -1)
    return np.concatenate([onehot, crossed], axis=1)


def check_group(train: Crops, test: Crops, config: CheckConfig) -> dict[str, dict]:
    """Per slot: all feature groups together (the headline), each group alone, chance, usable values.
    The size slot also gets `size_given_<category slot>`: size features per true category."""
    groups = tuple(g for g in FEATURE_GROUPS if g in train.features)
    if "appearance" in groups:
        train.features["appearance"], test.features["appearance"] = _pca(
            train.features["appearance"], test.features["appearance"], config.appearance_dims)
    noun = next(iter(train.labels))  # category / kind: the slot every expression names
    out = {}
    for slot in train.labels:
        full = probe_slot(train, test, slot, groups, config)
        by = {g: round(probe_slot(train, test, slot, (g,), config)["balanced_accuracy"], 3) for g in groups}
        by["all"] = round(full["balanced_accuracy"], 3)
        if slot == "size" and noun != slot:
            name, nouns = f"size_given_{noun}", sorted(set(train.labels[noun]))
            train.features[name] = _given(train, noun, nouns, "size")
            test.features[name] = _given(test, noun, nouns, "size")
            by[name] = round(probe_slot(train, test, slot, (name,), config)["balanced_accuracy"], 3)
        support = {v: test.labels[slot].count(v) for v in sorted(set(test.labels[slot]))}
        seen = [r for v, r in full["values"].items() if v in set(train.labels[slot])]
        values = {v: round(r, 3) for v, r in full["values"].items()}
        out[slot] = {"balanced_accuracy": round(full["balanced_accuracy"], 3),
                     "chance": round(1 / len(support), 3), "values": values, "by_features": by,
                     "usable": full["balanced_accuracy"] >= USABLE,
                     "usable_values": [v for v, r in full["values"].items() if r >= USABLE],
                     "support": support,
                     "unseen_in_train": sorted(set(support) - set(train.labels[slot])),
                     "balanced_accuracy_seen": round(float(np.mean(seen)), 3) if seen else None}
    return out


# ---------------------------------------------------------------------------------------------- text stats


def _percentile(values: list[int], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


def text_stats(ds: Dataset) -> dict[str, Any]:
    """Instruction counts, vocabulary, mean length and label-image pixel counts over every split."""
    counts, pixels, words, per_world = {}, {"target": [], "receptacle": []}, [], []
    for split in ("train", "val", "test"):
        n = 0
        for world in (ds.worlds(split) if split in ds.splits else []):
            by_id = {im.image_id: im for im in world.images}
            instructions = world.instructions
            n += len(instructions)
            per_world.append(len(instructions))
            for ins in instructions:
                words.append(WORD.findall(ins.instruction.lower()))
                for mode in ("target", "receptacle"):
                    im = by_id.get(ins.label_image(mode))
                    if im is not None:
                        pixels[mode].append(im.visible.get(getattr(ins, f"{mode}_id"), 0))
        counts[split] = n
    counts["per_world_mean"] = round(float(np.mean(per_world)), 2) if per_world else 0.0
    label = {m: {"median": _percentile(v, 50), "p10": _percentile(v, 10), "n": len(v)} for m, v in pixels.items()}
    return {"label_pixels": label, "instructions": counts,
            "vocabulary": len({w for ws in words for w in ws}),
            "mean_length": round(sum(map(len, words)) / len(words), 2) if words else 0.0}


# ---------------------------------------------------------------------------------------------- the check


def run_check(path: str | Path, config: CheckConfig = CheckConfig(), encoder: Any = "default",
              progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """The whole check as a JSON-ready dict. `encoder="default"` builds EfficientNet-Lite0 at
    `config.crop_size`; None leaves the appearance features out (tests of the plumbing)."""
    start = time.perf_counter()
    ds = open_dataset(path)
    try:
        # Every JSON file is read and checked before any image work, so a bad one fails at once.
        result: dict[str, Any] = {}
        text = text_stats(ds)
        cands = {(g, sp): _candidates(ds, sp, g) for g in config.groups for sp in ("train", "test")}
        for sp in ("train", "test"):
            if "objects" in config.groups and not cands[("objects", sp)]:
                raise CheckError(f"{path}: no object visible with >= {GROUPS['objects'][2]} pixels "
                                 f"in the {sp} split")
        if encoder == "default":
            from retrieval.encoders.efficientnet import EfficientNetLite0

            encoder = EfficientNetLite0(image_size=config.crop_size, batch_size=config.batch_size,
                                        threads=config.threads)
        crops: dict[str, dict[str, int]] = {}
        for group in config.groups:
            train, test = (collect_crops(ds, sp, group, config, encoder, progress, cands[(group, sp)])
                           for sp in ("train", "test"))
            key = "attributes" if group == "objects" else f"{group[:-1]}_attributes"
            result[key] = check_group(train, test, config) if len(train) and len(test) else {}
            crops[group] = {"train": len(train), "test": len(test)}
        result.update(text)
    except DatasetError as exc:
        raise CheckError(str(exc)) from None
    result["oracles"] = ds.manifest.get("oracles", {})
    result["crops"] = crops.get("objects", {"train": 0, "test": 0})
    for group, n in crops.items():
        if group != "objects":
            result[f"{group[:-1]}_crops"] = n
    result["config"] = {"max_crops_per_split": config.max_crops_per_split, "crop_size": config.crop_size,
                        "masked": config.masked, "usable_at": USABLE, "encoder": getattr(encoder, "version", None)}
    result["seconds"] = round(time.perf_counter() - start, 1)
    return _finite(result)


def _finite(x: Any) -> Any:
    """NaN / inf -> None, so the JSON is strict."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    return x


# Slots of referring expressions a check can rule on; the noun (category / kind) is always said.
RULED_SLOTS = ("colour", "material", "size")


def usable_slots(result: dict) -> dict[str, list[str] | None]:
    """The clause slots and values an instruction generator may use after a check (`BuildConfig.slots`):
    per kind of entity and slot ("object.colour", "receptacle.material", ...), the values the probe told
    apart with balanced accuracy >= USABLE on that kind's crops. A slot with no such value is left out, so
    the generator never says it of that kind; relations are kept (they are checked by uniqueness), and a
    relation naming a colour or material needs that value usable on the entity it names."""
    out: dict[str, list[str] | None] = {}
    for group, kind in (("attributes", "object"), ("receptacle_attributes", "receptacle")):
        for slot in RULED_SLOTS:
            values = (result.get(group) or {}).get(slot, {}).get("usable_values") or ()
            if values:
                out[f"{kind}.{slot}"] = sorted(values)
    out["relation"] = None
    return out
