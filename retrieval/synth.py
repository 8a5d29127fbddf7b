"""Tiny synthetic fetchcarry datasets in the worlds' on-disk layout, for retrieval tests and benchmarks: no
simulator is needed to build one.

Each world has a few coloured "furniture" rectangles (receptacles) and small coloured "objects"; each
image shows one piece of furniture and maybe objects, with a matching 16-bit segmentation image.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from PIL import Image

COLOURS = {"red": (200, 30, 30), "green": (30, 170, 40), "blue": (30, 60, 200), "yellow": (220, 210, 40),
           "white": (235, 235, 235), "black": (20, 20, 20)}
FURNITURE = ("table", "cabinet", "shelf")
OBJECTS = ("mug", "bottle")


def _draw(size, rng, furniture, objects, seg_ids):
    img = np.full((size, size, 3), 120, np.uint8) + rng.integers(0, 10, (size, size, 3), dtype=np.uint8)
    seg = np.zeros((size, size), np.uint16)
    visible = {}
    fid, fcol = furniture
    y0 = size // 2
    img[y0:, 4:size - 4] = COLOURS[fcol]
    seg[y0:, 4:size - 4] = seg_ids[fid]
    visible[fid] = int((seg == seg_ids[fid]).sum())
    for k, (oid, ocol, ocat) in enumerate(objects):
        h, w = (8, 8) if ocat == "mug" else (14, 5)
        x = 8 + k * 20
        img[y0 - h:y0, x:x + w] = COLOURS[ocol]
        seg[y0 - h:y0, x:x + w] = seg_ids[oid]
        visible[oid] = h * w
    return img, seg, visible


def make_dataset(root: Path, n_worlds: int = 3, images_per_world: int = 8, size: int = 64, seed: int = 0,
                 splits: dict[str, list[int]] | None = None, n_objects: int = 4) -> Path:
    """Write a dataset under `root` and return it. `splits` maps split name -> world indices."""
    rng = np.random.default_rng(seed)
    root = Path(root)
    world_ids = [f"w{i:02d}" for i in range(n_worlds)]
    if splits is None:
        splits = {"train": list(range(max(1, n_worlds - 1))), "val": [n_worlds - 1], "test": [n_worlds - 1]}
    manifest = {"schema": 1, "kind": "fetchcarry-dataset",
                "splits": {k: [world_ids[i] for i in v] for k, v in splits.items()}}
    root.mkdir(parents=True, exist_ok=True)
    (root / "manifest.json").write_text(json.dumps(manifest))
    colours = list(COLOURS)
    for wid in world_ids:
        wdir = root / "worlds" / wid
        (wdir / "images").mkdir(parents=True, exist_ok=True)
        furn = [(f"{wid}_f{j}", colours[(j * 2 + rng.integers(0, 2)) % len(colours)], FURNITURE[j % 3])
                for j in range(3)]
        objs = [(f"{wid}_o{j}", colours[rng.integers(0, len(colours))], OBJECTS[j % 2])
                for j in range(n_objects)]
        entities = [{"id": i, "category": c, "colour": col, "kind": "receptacle"} for i, col, c in furn]
        entities += [{"id": i, "category": c, "colour": col, "kind": "object"} for i, col, c in objs]
        seg_ids = {e["id"]: n + 1 for n, e in enumerate(entities)}
        (wdir / "world.json").write_text(json.dumps({"world_id": wid, "entities": entities}))
        records = []
        for n in range(images_per_world):
            f = furn[n % 3]
            chosen = [objs[i] for i in rng.choice(n_objects, size=int(rng.integers(0, 3)), replace=False)]
            img, seg, visible = _draw(size, rng, (f[0], f[1]), chosen, seg_ids)
            image_id = f"{wid}_i{n:02d}"
            Image.fromarray(img).save(wdir / "images" / f"{image_id}.png")
            Image.fromarray(seg).save(wdir / "images" / f"{image_id}.seg.png")
            records.append({"image_id": image_id, "path": f"images/{image_id}.png",
                            "base_pose": {"x": float(n), "y": 0.0, "yaw": 0.0}, "visible": visible})
        (wdir / "exploration.json").write_text(json.dumps({"world_id": wid, "images": records,
                                                           "seg_ids": seg_ids}))
        instructions = []
        for j, (oid, ocol, ocat) in enumerate(objs):
            fid, fcol, fcat = furn[j % 3]
            t_imgs = [r["image_id"] for r in records if oid in r["visible"]]
            r_imgs = [r["image_id"] for r in records if fid in r["visible"]]
            if not t_imgs or not r_imgs:
                continue
            instructions.append({
                "id": f"{wid}_q{j}", "instruction": f"bring the {ocol} {ocat} to the {fcol} {fcat}",
                "target_id": oid, "receptacle_id": fid,
                "target_phrase": f"the {ocol} {ocat}", "receptacle_phrase": f"the {fcol} {fcat}",
                "target_label_image": t_imgs[0], "receptacle_label_image": r_imgs[0],
                "target_images": t_imgs, "receptacle_images": r_imgs})
        (wdir / "instructions.json").write_text(json.dumps({"schema": 1, "instructions": instructions}))
    return root
