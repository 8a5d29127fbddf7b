"""Selector `oracle`: a simulated user who knows the truth, how the paper's "with user" numbers are
reproduced in batch (the default for `run` and `eval episodes`).

It picks, per mode, the highest-ranked image in the top-K that truly shows the entity (simulator
visibility), or none (a person saying "none of these"), and points at the entity in it: the pixel of its
ground-truth mask nearest the mask's centre, the box centre when the mask file cannot be read. It declares
that it reads ground truth (`ground_truth=True`, orchestrator/selectors/automatic.py): it alone is sent the
episode's ids and the images' visibility (plugins/roles/selection.py), and it cannot serve an episode
without ids. Its own module, so that no other selector's code sits beside ground truth.
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path
from typing import Any

from plugins.roles.selection import SelectionRequest
from plugins.types import ImageRecord, Selection


class OracleSelector:
    def __init__(self, config: dict[str, Any]):
        self.min_pixels = int(config.get("min_visible_pixels", 1))

    def select(self, request: SelectionRequest) -> Selection:
        chosen: dict[str, str | None] = {}
        pixels: dict[str, tuple[int, int] | None] = {}
        info: dict[str, Any] = {}
        for mode, entity in (("target", request.target_id), ("receptacle", request.receptacle_id)):
            if entity is None:
                raise ValueError(f"the oracle selector needs the episode's {mode} id; this episode has none")
            ids = request.rankings[mode].image_ids()[: request.k]
            hit = next((i for i in ids if request.images[i].shows(entity, self.min_pixels)), None)
            chosen[mode] = hit
            pixels[mode] = point_at(request.images[hit], entity) if hit is not None else None
            info[f"{mode}_rank"] = ids.index(hit) + 1 if hit is not None else "not in top-K"
        return Selection(chosen["target"], chosen["receptacle"], info, pixels["target"], pixels["receptacle"])


@lru_cache(maxsize=32)
def _seg_ids(exploration_json: str) -> dict[str, int]:
    try:
        return dict(json.loads(Path(exploration_json).read_text()).get("seg_ids", {}))
    except (OSError, ValueError):
        return {}


def point_at(record: ImageRecord, entity: str) -> tuple[int, int] | None:
    """Where a user who sees the truth points at `entity` in the image (see the module docstring). The
    entity's label comes from the `seg_ids` of the `exploration.json` beside the images."""
    from retrieval.data import DatasetError, load_seg
    from skills.perception import pixel_inside

    label = _seg_ids(str(Path(record.path).parent.parent / "exploration.json")).get(entity)
    seg_path = record.meta.get("seg")
    if label is not None and isinstance(seg_path, str):
        try:
            pixel = pixel_inside(load_seg(seg_path) == label)
        except DatasetError:
            pixel = None
        if pixel is not None:
            return pixel
    box = record.bbox.get(entity)
    return ((box[0] + box[2] - 1) // 2, (box[1] + box[3] - 1) // 2) if box else None
