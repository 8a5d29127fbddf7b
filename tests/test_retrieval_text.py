"""Phrase extraction over a table of sentence shapes."""

import pytest

from retrieval.text import head_noun, parse, score, token_f1

CASES = [
    ("take the red mug on the wooden table and put it on the white cabinet by the window",
     "the red mug on the wooden table", "the white cabinet by the window"),
    ("Bring the blue bottle to the kitchen counter.", "the blue bottle", "the kitchen counter"),
    ("Could you move the green bowl onto the black shelf?", "the green bowl", "the black shelf"),
    ("Put the yellow cup on the round table", "the yellow cup", "the round table"),
    ("put the mug on the table on the shelf by the door", "the mug on the table", "the shelf by the door"),
    ("Move the apple next to the sink to the dining table", "the apple next to the sink", "the dining table"),
    ("Place the box inside the wooden drawer", "the box", "the wooden drawer"),
    ("Grab the teddy bear and leave it on the sofa", "the teddy bear", "the sofa"),
    ("grab the duck, then drop it into the white bin", "the duck", "the white bin"),
    ("Pick up the can from the desk and place it in the cardboard box", "the can from the desk",
     "the cardboard box"),
    ("please pick the orange ball up and set it down on the bed for me", "the orange ball", "the bed"),
    ("Take the bread over to the counter near the fridge", "the bread", "the counter near the fridge"),
    ("Put the lemon away in the top drawer", "the lemon", "the top drawer"),
    ("Can you please carry the red mug on the small table to the white cabinet?",
     "the red mug on the small table", "the white cabinet"),
    ("I want you to put the cup on the shelf on the left", "the cup", "the shelf on the left"),
    ("Put the cup on the table in the kitchen", "the cup", "the table in the kitchen"),
    ("Put the bottle on top of the fridge", "the bottle", "the fridge"),
    ("Put the mug next to the sink", "the mug", "the sink"),
    ("The purple jenga block should go on the tv stand", "the purple jenga block", "the tv stand"),
    ("Fetch the milk carton and bring it to the kitchen table", "the milk carton", "the kitchen table"),
    ("Deliver the green cup to the table by the window, thanks", "the green cup", "the table by the window"),
    ("Move the black mug from the shelf to the desk", "the black mug from the shelf", "the desk"),
]


@pytest.mark.parametrize("instruction,target,receptacle", CASES)
def test_phrases(instruction, target, receptacle):
    p = parse(instruction)
    assert p.matched
    assert (p.target_phrase, p.receptacle_phrase) == (target, receptacle)
    assert p.standardized == f"carry {target} to {receptacle}"
    assert p.phrase("target") == target and p.phrase("receptacle") == receptacle


def test_noun_phrases():
    p = parse("take the red mug on the wooden table and put it on the white cabinet by the window")
    assert p.noun_phrases == ("the red mug", "the wooden table", "the white cabinet", "the window")


def test_fallback_and_errors():
    p = parse("the red mug please")
    assert not p.matched
    assert p.target_phrase == "the red mug" and p.receptacle_phrase == ""
    assert p.phrase("receptacle") == "the red mug"
    with pytest.raises(ValueError):
        parse("  ?! ")
    with pytest.raises(ValueError):
        p.phrase("object")


def test_floor_is_a_receptacle_and_rooms_are_not():
    assert parse("put the sock on the floor").receptacle_phrase == "the floor"
    assert parse("put the cup in the kitchen on the table").receptacle_phrase == "the table"


def test_generated_instructions():
    """The worlds' generator (worlds/instructions.py) against the extractor: retrieval/ does not import
    worlds/, the test does. 40 worlds, ~800 instructions, every sentence shape."""
    from plugins.types import Exploration, ImageRecord, Pose2D
    from worlds.generator import generate
    from worlds.instructions import make_instructions

    cases = []
    for seed in range(40):
        spec = generate(seed)
        ex = Exploration(spec.world_id, (ImageRecord("im0", "images/im0.png", Pose2D(0, 0, 0),
                                                     visible={e: 500 for e in spec.entity_ids()}),))
        cases += [{"instruction": i["instruction"], "target": i["target_phrase"],
                   "receptacle": i["receptacle_phrase"]}
                  for i in make_instructions(spec, ex, seed)["instructions"]]
    s = score(cases)
    assert s["cases"] > 700
    assert s["target_exact"] >= 0.99 and s["receptacle_exact"] >= 0.99, s
    assert s["target_head"] >= 0.99 and s["receptacle_head"] >= 0.99, s


def test_more_shapes():
    cases = [
        ("Could the orange cup on the windowsill be moved to the nightstand?", "the orange cup on the windowsill",
         "the nightstand"),
        ("Would you mind bringing the pink ball over to the couch?", "the pink ball", "the couch"),
        ("I'd like the large white vase moved onto the shelf next to the sofa", "the large white vase",
         "the shelf next to the sofa"),
        ("See the purple candle on the nightstand? Move it to the dining table.",
         "the purple candle on the nightstand", "the dining table"),
        ("The can by the washer: put it on the counter please.", "the can by the washer", "the counter"),
        ("Books don't belong on the bed. Put the green book on the desk please.", "the green book", "the desk"),
        ("Put the cup on the shelf by the door to the kitchen", "the cup", "the shelf by the door to the kitchen"),
        ("mug to the sink pls", "mug", "the sink"),
        ("Drop off the tin at the dining table that is in the dining area and near the door",
         "the tin", "the dining table that is in the dining area and near the door"),
        ("Move the mug onto the desk as a favour, I'm heading out to the gym later.", "the mug", "the desk"),
    ]
    for text, target, receptacle in cases:
        p = parse(text)
        assert (p.target_phrase, p.receptacle_phrase) == (target, receptacle), text


def test_head_noun_and_f1():
    assert head_noun("the small red mug on the table") == "mug"
    assert head_noun("The remote control") == "control"
    assert head_noun("my phone off the nightstand") == "phone"
    assert head_noun("the book i was reading, the red one") == "book"
    assert token_f1("the red mug", "a red mug") == 1.0
    assert token_f1("the red mug", "the blue mug") == 0.5
    assert token_f1("", "the mug") == 0.0
    # The score is not trivially 1: a wrong expectation lowers it.
    s = score([{"instruction": "put the red mug on the table", "target": "the blue cup", "receptacle": "the table"}])
    assert s["target_head"] == 0.0 and s["receptacle_head"] == 1.0 and s["target_f1"] == 0.0


def test_noun_phrases_of_relations():
    from retrieval.text import noun_phrases

    assert noun_phrases("the can to the right of the red cup and in the living room") == [
        "the can", "the red cup", "the living room"]
    assert noun_phrases("the bottle in front of the tv") == ["the bottle", "the tv"]
