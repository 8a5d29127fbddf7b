"""Referring expressions and ground truth, on generated specs with a synthetic exploration (no simulator)."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from plugins.types import Exploration, ImageRecord, Pose2D
from retrieval.metrics import recall_at_k
from worlds.catalog import COLOURS
from worlds.generator import generate
from worlds.instructions import (
    DEFAULT_COUNT,
    OBJECT_MIN_PIXELS,
    SHAPES,
    SIZE_WORDS,
    colour_words,
    ground_truth,
    make_instructions,
    material_words,
    object_clauses,
    object_nouns,
    receptacle_clauses,
    receptacle_nouns,
    refer,
    text_stats,
)
from worlds.oracles import rank_by_score, world_oracle_recalls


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


def _adjectives(phrase: str, nouns: tuple[str, ...]) -> list[str]:
    """The words between 'the' and the noun (whichever synonym the phrase uses)."""
    words = phrase.split()
    for noun in sorted(nouns, key=len, reverse=True):
        n = noun.split()
        for i in range(1, len(words) - len(n) + 1):
            if words[i:i + len(n)] == n:
                return words[1:i]
    raise AssertionError(f"no noun of {nouns} in {phrase!r}")


def test_adjectives_are_true_and_adjective_only_phrases_unique():
    """Independent of the Clause machinery: every adjective before the noun names the target's own colour,
    material or size (or a synonym), and a phrase made of adjectives only fits no other look-alike."""
    checked = 0
    for seed in range(15):
        spec = generate(seed)
        for i in make_instructions(spec, _everything_visible(spec), seed)["instructions"]:
            o = spec.object(i["target_id"])
            adjs = _adjectives(i["target_phrase"], object_nouns(o.category))
            true_words = {*colour_words(o.colour), *material_words(o.material, o.category),
                          *SIZE_WORDS[o.size]}
            assert all(a in true_words for a in adjs), (i["target_phrase"], o)
            if all(c[0] != "relation" for c in i["target_clauses"]):
                for other in spec.objects:
                    if other.id != o.id and other.category == o.category:
                        theirs = {*colour_words(other.colour), *material_words(other.material, o.category),
                                  *SIZE_WORDS[other.size]}
                        assert not all(a in theirs for a in adjs) or not adjs, (i["target_phrase"], other)
            r = spec.receptacle(i["receptacle_id"])
            room = spec.room(r.room).name
            radjs = _adjectives(i["receptacle_phrase"], receptacle_nouns(r.kind, room))
            assert all(a in {*colour_words(r.colour), *material_words(r.material, r.kind), *SIZE_WORDS[r.size]}
                       for a in radjs), (i["receptacle_phrase"], r)
            checked += 1
    assert checked > 200


def test_twenty_distinct_pairs_per_world_and_stats():
    for seed in range(12):
        spec = generate(seed)
        doc = make_instructions(spec, _everything_visible(spec), seed)
        ins, stats = doc["instructions"], doc["stats"]
        pairs = {(i["target_id"], i["receptacle_id"]) for i in ins}
        assert len(pairs) == len(ins) == stats["made"]
        assert stats["requested"] == DEFAULT_COUNT == 20
        assert len(ins) == min(20, stats["pairs_possible"]) or stats["short"]
        assert stats["short"] == (len(ins) < 20)
        if stats["pairs_possible"] >= 40:  # several receptacles per target, many targets
            assert len(ins) == 20 and stats["targets"] >= 7
        assert len({i["id"] for i in ins}) == len(ins)


def test_slots_restrict_the_clauses():
    for seed in range(8):
        spec = generate(seed)
        ex = _everything_visible(spec)
        doc = make_instructions(spec, ex, seed, slots=("size", "relation"))
        for i in doc["instructions"]:
            for slot, value, words in i["target_clauses"] + i["receptacle_clauses"]:
                assert slot in ("size", "relation"), (slot, value)
                for colour in COLOURS:
                    assert colour not in words.split(), words  # "on the white table" uses the colour slot
        doc = make_instructions(spec, ex, seed, slots={"colour": ["red", "blue"], "relation": ["room"]})
        for i in doc["instructions"]:
            for slot, value, _ in i["target_clauses"] + i["receptacle_clauses"]:
                assert (slot, value) in {("colour", "red"), ("colour", "blue"), ("relation", "room")}
        assert doc["stats"]["slots"] == {"colour": ["blue", "red"], "relation": ["room"]}


def test_slots_per_kind_of_entity():
    """"object.colour" rules objects' colours (also in "next to the red cup"), "receptacle.colour" the
    furniture's (also in "on the white table"); a kind with no key of a slot never gets that slot."""
    slots = {"object.colour": ["red", "blue"], "receptacle.material": ["wood"], "relation": None}
    seen = set()
    for seed in range(8):
        spec = generate(seed)
        objects = {o.id: o for o in spec.objects}
        recs = {r.id: r for r in spec.receptacles}
        doc = make_instructions(spec, _everything_visible(spec), seed, slots=slots)
        for i in doc["instructions"]:
            for slot, value, words in i["target_clauses"]:
                seen.add((slot, value))
                assert slot in ("colour", "relation"), (slot, value)
                assert slot != "colour" or value in ("red", "blue")
                support = recs[objects[i["target_id"]].on]
                if words.startswith("on the") and support.colour in words.split():
                    pytest.fail(f"receptacle colour said without receptacle.colour: {words}")
            for slot, value, _ in i["receptacle_clauses"]:
                seen.add((slot, value))
                assert slot in ("material", "relation"), (slot, value)
                assert slot != "material" or value == "wood"
    assert ("colour", "red") in seen and ("material", "wood") in seen


def test_no_invented_scene_features():
    """Doors only where the spec has them (between rooms); the spec has no windows, so never a window."""
    seen_door = False
    for seed in range(30):
        spec = generate(seed)
        for i in make_instructions(spec, _everything_visible(spec), seed)["instructions"]:
            text = i["instruction"].lower()
            assert "window" not in text
            if "door" in i["receptacle_phrase"]:
                seen_door = True
                assert len(spec.rooms) > 1
    assert seen_door


def test_instructions_shape_and_variety():
    docs = []
    for seed in range(40):
        spec = generate(seed)
        doc = make_instructions(spec, _everything_visible(spec), seed)
        assert doc["schema"] == 1
        for i in doc["instructions"]:
            text = i["instruction"].lower()  # a shape may start with the target: "The mug should ..."
            assert i["target_phrase"] in text and i["receptacle_phrase"] in text
            assert spec.object(i["target_id"]).on != i["receptacle_id"]
            assert i["target_label_image"] in i["target_images"]
            assert i["receptacle_label_image"] in i["receptacle_images"]
            assert 0 <= i["shape"] < len(SHAPES)
        docs.append(doc)
    stats = text_stats(docs)
    assert len(SHAPES) >= 60 and stats["sentence_shapes"] == len(SHAPES)
    assert stats["sentence_shapes_used"] >= 60
    assert 12 <= stats["mean_instruction_length"] <= 18
    assert stats["vocabulary"] >= 450  # 40 worlds; 600 worlds reach 850 (worlds/README.md)
    assert stats["instructions_per_world"]["max"] == 20
    # Not degenerate: no shape takes more than 5% of the instructions.
    counts = Counter(i["shape"] for d in docs for i in d["instructions"])
    assert max(counts.values()) <= 0.05 * stats["instructions"]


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


def test_oracle_recall_leaves_out_instructions_without_ground_truth():
    """The oracles use retrieval.metrics.recall_at_k (which raises without ground truth): an instruction
    with no true image in a mode is left out of that mode's mean, and a world with none gives NaN."""
    spec = generate(1)
    ex = _everything_visible(spec)
    ids = [im.image_id for im in ex.images]
    obj = spec.objects[0]
    ins = {"id": "a", "target_id": obj.id, "receptacle_id": spec.receptacles[0].id,
           "target_images": ids[:3], "receptacle_images": ids[:2]}
    alone = world_oracle_recalls(spec, ex, [ins], seed=0)
    none = {**ins, "id": "b", "target_images": [], "receptacle_images": []}
    assert world_oracle_recalls(spec, ex, [ins, none], seed=0) == alone
    assert all(np.isnan(v) for v in world_oracle_recalls(spec, ex, [none], seed=0).values())
    with pytest.raises(ValueError, match="undefined"):
        recall_at_k(ids, [], 10)


def test_colour_words_stay_true_to_the_rendered_colours():
    """Synonyms only where the rendered colour is that colour (worlds/catalog.py COLOURS): gray for grey,
    tan for beige (0.85, 0.76, 0.58); never e.g. navy for blue (0.10, 0.25, 0.85)."""
    allowed = {"grey": {"grey", "gray"}, "beige": {"beige", "tan"}}
    for colour in COLOURS:
        assert set(colour_words(colour)) <= allowed.get(colour, {colour}), colour
