"""Phrase extraction over a table of sentence shapes."""

import pytest

from retrieval.text import parse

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


# The instruction templates and phrase shapes of the worlds' generator (worlds/instructions.py), restated
# here because retrieval/ does not import worlds/.
TEMPLATES = (
    "Bring {t} to {r}.", "Take {t} and put it on {r}.", "Could you move {t} onto {r}?",
    "Please put {t} on {r}.", "Move {t} to {r}.", "Carry {t} over to {r}.",
    "Pick up {t} and place it on {r}.", "I need {t} on {r}, please.", "Would you take {t} to {r}?",
    "Put {t} onto {r}.",
    "Go get {t} and leave it on {r}.", "Can you bring {t} over to {r}?",
)
TARGETS = ("the mug", "the small red ceramic mug", "the bowl on the white table", "the cup in the kitchen",
           "the bottle next to the green box", "the apple to the left of the black bowl",
           "the can to the right of the red cup and in the living room",
           "the blue plastic bottle on the shelf")
RECEPTACLES = ("the table", "the large wooden cabinet", "the shelf in the study",
               "the sofa next to the table", "the white counter in the dining room and next to the fridge")


@pytest.mark.parametrize("template", TEMPLATES)
def test_worlds_templates(template):
    for t in TARGETS:
        for r in RECEPTACLES:
            p = parse(template.format(t=t, r=r))
            assert (p.target_phrase, p.receptacle_phrase) == (t, r), template.format(t=t, r=r)


def test_noun_phrases_of_relations():
    from retrieval.text import noun_phrases

    assert noun_phrases("the can to the right of the red cup and in the living room") == [
        "the can", "the red cup", "the living room"]
    assert noun_phrases("the bottle in front of the tv") == ["the bottle", "the tv"]
