"""Referring expressions and ground truth, on generated specs with a synthetic exploration (no simulator)."""

from __future__ import annotations

import numpy as np

from plugins.types import Exploration, ImageRecord, Pose2D
from worlds.generator import generate
from worlds.instructions import (
    OBJECT_MIN_PIXELS,
    TEMPLATES,
    ground_truth,
    make_instructions,
    object_clauses,
    receptacle_clauses,
    refer,
)
from worlds.oracles import rank_by_score, recall_at_k


def _everything_visible(spec) -> Exploration:
    ids = spec.entity_ids()
    images = tuple(ImageRecord(f"im{i}", f"images/im{i}.png", Pose2D(0, 0, 0),
                               visible={e: 500 + 10 * i for e in ids[i % 3::2]}) for i in range(12))
    return Exploration(spec.world_id, images)


def test_referring_expressions_pick_exactly_one_lookalike():
    rng = np.random.default_rng(0)
    checked = 0
    for seed in range(15):
        spec = generate(seed)
        for obj in spec.objects:
            same = [o for o in spec.objects if o.category == obj.category]
            if len(same) < 2:
                continue
            found = refer(rng, obj.category, obj, same, object_clauses(spec, obj))
            if found is None:
                continue
            phrase, clauses = found
            matching = [o for o in same if all(c.admits(o) for c in clauses)]
            assert matching == [obj], phrase
            assert obj.category in phrase
            checked += 1
        for rec in spec.receptacles:
            same = [r for r in spec.receptacles if r.kind == rec.kind]
            found = refer(rng, rec.kind, rec, same, receptacle_clauses(spec, rec))
            if found is not None and len(same) > 1:
                assert [r for r in same if all(c.admits(r) for c in found[1])] == [rec], found[0]
    assert checked > 50


def test_adjective_only_phrases_are_unique_by_attributes_alone():
    """An independent check: a phrase made of adjectives only must not fit another look-alike."""
    for seed in range(15):
        spec = generate(seed)
        ins = make_instructions(spec, _everything_visible(spec), seed)["instructions"]
        for i in ins:
            phrase = i["target_phrase"]
            target = spec.object(i["target_id"])
            words = phrase.split()
            if any(w in words for w in ("on", "in", "next", "left", "right")):
                continue
            for o in spec.objects:
                if o.id != target.id and o.category == target.category:
                    attrs = {o.colour, o.material, o.size}
                    assert not all(w in attrs for w in words[1:-len(o.category.split())]), (phrase, o)


def test_instructions_shape_and_variety():
    verbs = set()
    for seed in range(10):
        spec = generate(seed)
        doc = make_instructions(spec, _everything_visible(spec), seed)
        assert doc["schema"] == 1
        for i in doc["instructions"]:
            assert i["target_phrase"] in i["instruction"] and i["receptacle_phrase"] in i["instruction"]
            assert spec.object(i["target_id"]).on != i["receptacle_id"]
            assert i["target_label_image"] in i["target_images"]
            assert i["receptacle_label_image"] in i["receptacle_images"]
            verbs.add(i["instruction"].split()[0])
        assert len({i["target_id"] for i in doc["instructions"]}) == len(doc["instructions"])
    assert len(verbs) >= 6 and len(TEMPLATES) >= 10


def test_ground_truth_best_view_and_threshold():
    spec = generate(1)
    ex = _everything_visible(spec)
    eid = spec.objects[0].id
    shown, best = ground_truth(ex, eid, OBJECT_MIN_PIXELS)
    pixels = {im.image_id: im.visible.get(eid, 0) for im in ex.images}
    assert best == max(shown, key=lambda i: (pixels[i], -int(i[2:])))
    assert all(pixels[i] >= OBJECT_MIN_PIXELS for i in shown)


def test_recall_and_seeded_tie_break():
    ids = [f"i{n}" for n in range(30)]
    scores = [1.0] * 20 + [0.0] * 10
    a = rank_by_score(ids, scores, 5, "x")
    assert a == rank_by_score(ids, scores, 5, "x") and a != rank_by_score(ids, scores, 6, "x")
    assert set(a[:20]) == set(ids[:20])
    assert recall_at_k(a, ids[:20], 10) == 0.5
