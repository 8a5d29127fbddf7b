"""What the `oracle-*` skills read from ground truth to know which entity a sighting shows: the simulator's
mask of the selected image (`meta["seg"]`, labels = `world.seg_ids`).

The entity is the one under the sighting's pixel (or, off any entity of the wanted kind, the one with a
pixel nearest it); without a pixel, the entity of that kind whose mask centre is nearest the image centre —
the same rule the perception skills apply to their own segments, so both kinds of skill act on the same
choice.
"""

from __future__ import annotations

import numpy as np

from plugins.roles.skills import Sighting
from retrieval.data import DatasetError, load_seg
from retrieval.segmenters import sibling


def sighted_entity(world, sighting: Sighting, kind: str) -> str | None:
    """The id of the object (`kind="object"`) or receptacle (`"receptacle"`) the sighting shows; None when
    the image shows none (or its mask is missing)."""
    rec = sighting.image
    path = rec.meta.get("seg") if isinstance(rec.meta.get("seg"), str) else sibling(rec.path, ".seg.png")
    try:
        seg = load_seg(path)
    except DatasetError:
        return None
    ids = {o.id for o in world.spec.objects} if kind == "object" else {r.id for r in world.spec.receptacles}
    names = {label: eid for eid, label in world.seg_ids.items() if eid in ids}
    present = [label for label in np.unique(seg) if int(label) in names]
    if not present:
        return None
    h, w = seg.shape
    if sighting.pixel is not None:
        u, v = sighting.pixel
        if 0 <= v < h and 0 <= u < w and int(seg[v, u]) in names:
            return names[int(seg[v, u])]
        vs, us = np.nonzero(np.isin(seg, present))
        k = int(np.argmin((us - u) ** 2 + (vs - v) ** 2))
        return names[int(seg[vs[k], us[k]])]

    def off_centre(label) -> float:
        vs, us = np.nonzero(seg == label)
        return float((us.mean() - (w - 1) / 2) ** 2 + (vs.mean() - (h - 1) / 2) ** 2)

    return names[int(min(present, key=off_centre))]
