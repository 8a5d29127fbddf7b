"""A small hand-made dataset for `dataset check`, in the worlds layout, without the simulator.

What is visible is known by construction: an object's colour is painted (with multiplicative noise), its
size (small / large) is its drawn extent at a fixed depth, its category (mug / bottle) is its shape; its
material is drawn at random and never drawn, so a probe for material must stay near chance.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from PIL import Image

COLOURS = {"red": (200, 30, 30), "green": (30, 170, 40), "blue": (30, 60, 200), "yellow": (220, 210, 40),
           "purple": (130, 40, 170)}
MATERIALS = ("wood", "metal", "plastic")
# (height, width) in pixels at DEPTH_MM; the small ones stay above instructions.OBJECT_MIN_PIXELS (47 at 320²)
SHAPES = {("mug", "small"): (8, 8), ("mug", "large"): (16, 16), ("bottle", "small"): (12, 5),
          ("bottle", "large"): (24, 10)}
DEPTH_MM = 2000
SIZE = 64
FOCAL = 60.0


def _world(rng: np.random.Generator, wid: str, n_objects: int) -> dict:
    recs = [{"id": "rec0", "kind": str(rng.choice(["table", "shelf"])), "colour": "white",
             "material": str(rng.choice(MATERIALS)), "size": "medium"}]
    objs = [{"id": f"obj{j}", "category": str(rng.choice(["mug", "bottle"])),
             "colour": str(rng.choice(list(COLOURS))), "material": str(rng.choice(MATERIALS)),
             "size": str(rng.choice(["small", "large"])), "on": "rec0"} for j in range(n_objects)]
    return {"schema": 1, "kind": "fetchcarry-world", "world_id": wid, "receptacles": recs, "objects": objs}


def _image(rng: np.random.Generator, world: dict, shown: list[dict], seg_ids: dict[str, int]):
    img = (rng.integers(100, 140, (SIZE, SIZE, 3))).astype(np.float64)
    seg = np.zeros((SIZE, SIZE), np.uint16)
    depth = np.full((SIZE, SIZE), 4000, np.uint16)
    y0 = SIZE // 2 + 4
    img[y0:, 2:SIZE - 2] = (235, 235, 235)
    seg[y0:, 2:SIZE - 2] = seg_ids["rec0"]
    depth[y0:, 2:SIZE - 2] = DEPTH_MM
    for k, o in enumerate(shown):
        h, w = SHAPES[(o["category"], o["size"])]
        x = 3 + k * 20 + int(rng.integers(0, 4))
        img[y0 - h:y0, x:x + w] = COLOURS[o["colour"]]
        seg[y0 - h:y0, x:x + w] = seg_ids[o["id"]]
        depth[y0 - h:y0, x:x + w] = DEPTH_MM
    img *= rng.uniform(0.85, 1.15, (SIZE, SIZE, 1))  # multiplicative: colours keep their hue
    img = np.clip(img, 0, 255).astype(np.uint8)
    visible = {eid: int((seg == n).sum()) for eid, n in seg_ids.items() if (seg == n).any()}
    return img, seg, depth, visible


def make_check_dataset(root: Path, n_worlds: int = 10, images_per_world: int = 12, n_objects: int = 6,
                       seed: int = 0, splits: dict[str, list[int]] | None = None) -> Path:
    """Write the dataset under `root` and return it; `splits` maps split name -> world indices."""
    rng = np.random.default_rng(seed)
    root = Path(root)
    ids = [f"w{i:02d}" for i in range(n_worlds)]
    splits = splits or {"train": list(range(n_worlds - 4)), "val": [n_worlds - 4, n_worlds - 3],
                        "test": [n_worlds - 2, n_worlds - 1]}
    root.mkdir(parents=True, exist_ok=True)
    (root / "manifest.json").write_text(json.dumps({
        "schema": 1, "kind": "fetchcarry-dataset", "seed": seed,
        "splits": {k: [ids[i] for i in v] for k, v in splits.items()},
        "oracles": {"k": 10, "split": "test", "recall": {"target_mode_receptacle_only": 0.3}}}))
    for wid in ids:
        w = root / "worlds" / wid
        (w / "images").mkdir(parents=True)
        world = _world(rng, wid, n_objects)
        entities = world["receptacles"] + world["objects"]
        seg_ids = {e["id"]: n + 1 for n, e in enumerate(entities)}
        records = []
        for n in range(images_per_world):
            shown = [world["objects"][i] for i in rng.choice(n_objects, 3, replace=False)]
            img, seg, depth, visible = _image(rng, world, shown, seg_ids)
            image_id = f"{wid}_i{n:02d}"
            Image.fromarray(img).save(w / "images" / f"{image_id}.png")
            Image.fromarray(seg).save(w / "images" / f"{image_id}.seg.png")
            Image.fromarray(depth).save(w / "images" / f"{image_id}.depth.png")
            records.append({"image_id": image_id, "path": f"images/{image_id}.png",
                            "base_pose": {"x": float(n), "y": 0.0, "yaw": 0.0}, "visible": visible,
                            "meta": {"seg": f"images/{image_id}.seg.png",
                                     "depth": f"images/{image_id}.depth.png"}})
        (w / "world.json").write_text(json.dumps(world))
        camera = {"width": SIZE, "height": SIZE, "intrinsic": [[FOCAL, 0, SIZE / 2], [0, FOCAL, SIZE / 2],
                                                                [0, 0, 1]]}
        (w / "exploration.json").write_text(json.dumps({"world_id": wid, "images": records,
                                                        "seg_ids": seg_ids, "camera": camera}))
        instructions = []
        for j, o in enumerate(world["objects"]):
            shows = [r for r in records if r["visible"].get(o["id"], 0) >= 30]
            if not shows:
                continue
            best = max(shows, key=lambda r: r["visible"][o["id"]])
            instructions.append({
                "id": f"{wid}_q{j}", "instruction": f"Bring the {o['colour']} {o['category']} to the table",
                "target_id": o["id"], "receptacle_id": "rec0", "target_label_image": best["image_id"],
                "receptacle_label_image": records[0]["image_id"],
                "target_images": [r["image_id"] for r in shows],
                "receptacle_images": [r["image_id"] for r in records]})
        (w / "instructions.json").write_text(json.dumps({"schema": 1, "world_id": wid,
                                                         "instructions": instructions}))
        (w / ".complete").write_text("{}")
    return root
