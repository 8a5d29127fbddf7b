"""Fetch-and-carry instructions with referring expressions, and their ground truth from exploration.

Why referring expressions: worlds hold look-alikes on purpose (several mugs, several tables); an
instruction is only useful if its target phrase picks out exactly one object and its receptacle phrase
exactly one receptacle. Phrases are built from ground-truth attributes (category, colour, material, size),
relations (on X, next to Y, left/right of Z as seen facing the furniture, in the R room, in the room with
the K, near the door) and checked for uniqueness: each attribute or relation is a `Clause`, a predicate over
the world's entities, and a clause set is kept only when its predicates match the one intended entity.

Wording: a clause has canonical words (used for the uniqueness check and stored with the instruction) and
surface variants that say the same thing ("grey"/"gray", "wooden"/"wood", "on the white cupboard"/"sitting
on the white cabinet", "in the lounge"/"in the living room"); nouns have synonyms people use (sofa/couch,
nightstand/bedside table); the sentence comes from one of `SHAPES` (imperatives, two clauses, passives,
wishes, questions, left dislocation, ...) with optional politeness, filler clauses and reasons. Every word
is true of the world: colours are catalog colour names (plus "gray" and "tan" for grey and beige), the
door clause only where the spec has doors (between rooms), never windows (the spec has none). Reasons
("I'm expecting a call") speak about the speaker, not the scene.

`slots` restricts which clauses may be used (e.g. only attributes a perception probe can see): a tuple of
slot names ("colour", "material", "size", "relation") or a mapping slot -> allowed values (None: all);
relation values are relation kinds (`RELATIONS`). A relation that names a colour or material
("on the white table") needs that slot and value too. A key may name whose attribute it rules,
"object.colour" or "receptacle.material" (a probe tells colours apart on furniture better than on a small
object); such a key wins over the plain slot name for that kind of entity.

Ground truth per instruction and mode, from exploration visibility:
- `*_images`: every image that truly shows the entity (>= OBJECT_MIN_PIXELS / RECEPTACLE_MIN_PIXELS visible
  pixels in segmentation), sorted by image id;
- `*_label_image`: the single best view (most visible pixels; ties: smallest image id), as the paper's
  dataset labels one image per instruction and mode.
"""

from __future__ import annotations

import itertools
import math
import re
from collections import Counter
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

from plugins.types import Exploration
from worlds.spec import Receptacle, WorldObject, WorldSpec

SCHEMA = 1
# "Truly shows" thresholds, set at 256x256 (30: a recognisable object, about 6x6 pixels; 120: about 11x11
# pixels of furniture) and scaled by image area to IMAGE_SIZE (= worlds.env.CAMERA_SIZE, checked by a test).
IMAGE_SIZE = 320
OBJECT_MIN_PIXELS = round(30 * (IMAGE_SIZE / 256) ** 2)  # 47 at 320x320
RECEPTACLE_MIN_PIXELS = round(120 * (IMAGE_SIZE / 256) ** 2)  # 188 at 320x320
NEAR = 0.6  # metres: "next to" for objects on the same surface
NEAR_FURNITURE = 1.6  # metres between furniture footprints for "next to the <furniture>"
SIDE_MARGIN = 0.08  # metres along the furniture's width before "left of" / "right of" applies
NEAR_DOOR = 1.8  # metres from a door's centre to a footprint for "near the door" (doors keep 1.2 m free)
DEFAULT_COUNT = 20
SLOTS = ("colour", "material", "size", "relation")
RELATIONS = ("support", "room", "neighbour", "side", "furniture", "door")
WORD = re.compile(r"[a-z]+")

# -- words -----------------------------------------------------------------------------------------------
# Only words that are true of what renders (worlds/catalog.py COLOURS): "gray" is grey, beige
# (0.85, 0.76, 0.58) reads as tan; no "navy" for blue (0.10, 0.25, 0.85) and no "turquoise" for teal.
COLOUR_WORDS = {"grey": ("grey", "gray"), "beige": ("beige", "tan")}
SIZE_WORDS = {"small": ("small", "little"), "large": ("large", "big"),
              "medium": ("medium", "medium-sized", "mid-sized")}
MATERIAL_WORDS = {"wood": ("wooden", "wood"), "metal": ("metal", "metallic"), "ceramic": ("ceramic",),
                  "fabric": ("fabric", "cloth")}
# Material words that fit some nouns only ("a steel can", "a cardboard box", "a porcelain vase").
MATERIAL_BY_NOUN = {
    ("metal", "can"): ("metal", "metallic", "steel", "tin"), ("metal", "table"): ("metal", "metallic", "steel"),
    ("metal", "shelf"): ("metal", "metallic", "steel"), ("metal", "cabinet"): ("metal", "metallic", "steel"),
    ("metal", "desk"): ("metal", "metallic", "steel"), ("paper", "box"): ("cardboard", "paper"),
    ("ceramic", "mug"): ("ceramic", "porcelain"), ("ceramic", "vase"): ("ceramic", "porcelain"),
    ("ceramic", "plate"): ("ceramic", "porcelain"), ("ceramic", "bowl"): ("ceramic", "porcelain"),
    ("ceramic", "jar"): ("ceramic", "porcelain"), ("ceramic", "sink counter"): ("ceramic", "porcelain"),
    ("fabric", "sofa"): ("fabric", "cloth", "upholstered"), ("fabric", "bed"): ("fabric", "upholstered"),
}
OBJECT_NOUNS = {
    "mug": ("mug", "mug", "coffee mug"), "cup": ("cup", "cup", "tumbler"), "can": ("can", "can", "tin"),
    "box": ("box", "box", "carton"), "toy block": ("toy block", "building block", "block", "toy cube"),
    "remote control": ("remote control", "remote", "tv remote"),
    "phone": ("phone", "smartphone", "mobile phone", "cell phone", "mobile"),
    "book": ("book", "book", "paperback"), "candle": ("candle", "candle", "pillar candle"),
    "vase": ("vase", "vase", "flower vase"), "bottle": ("bottle", "bottle", "water bottle"),
    "sponge": ("sponge", "sponge", "cleaning sponge"), "ball": ("ball", "ball", "toy ball"),
}
RECEPTACLE_NOUNS = {
    "desk": ("desk", "desk", "writing desk", "work desk"), "shelf": ("shelf", "bookshelf", "shelving unit", "bookcase"),
    "cabinet": ("cabinet", "cupboard", "storage cabinet"), "counter": ("counter", "countertop", "kitchen counter"),
    "sofa": ("sofa", "couch", "settee"), "nightstand": ("nightstand", "bedside table", "night table"),
    "washing machine": ("washing machine", "washer", "laundry machine"),
    "dining table": ("dining table", "dinner table"), "tv stand": ("tv stand", "tv cabinet", "tv unit"),
    "dresser": ("dresser", "chest of drawers"),
}
SINK_NOUNS = {"kitchen": ("sink counter", "kitchen sink", "sink"),
              "bathroom": ("sink counter", "bathroom sink", "sink", "vanity", "washbasin")}
ROOM_WORDS = {"kitchen": ("kitchen", "kitchen", "kitchen area"), "dining room": ("dining room", "dining area"),
              "living room": ("living room", "living room", "lounge", "sitting room"),
              "study": ("study", "study", "office", "home office"), "hallway": ("hallway", "hall", "corridor"),
              "laundry room": ("laundry room", "utility room"), "bathroom": ("bathroom", "bathroom", "washroom")}
SUPPORT_PREPS = ("on", "on", "on", "sitting on", "resting on", "that is on", "which is on", "that's on",
                 "currently on", "left on")
SOURCE_PREPS = ("from", "from", "off")  # only in shapes whose verb takes a source ("take X from Y")
NEXT_PREPS = ("next to", "next to", "beside", "near", "by", "close to", "right next to")
ROOM_PREPS = ("in", "in", "in", "over in", "that is in")


def colour_words(colour: str) -> tuple[str, ...]:
    return COLOUR_WORDS.get(colour, (colour,))


def material_words(material: str, noun: str) -> tuple[str, ...]:
    return MATERIAL_BY_NOUN.get((material, noun), MATERIAL_WORDS.get(material, (material,)))


def object_nouns(category: str) -> tuple[str, ...]:
    return OBJECT_NOUNS.get(category, (category,))


def receptacle_nouns(kind: str, room_name: str) -> tuple[str, ...]:
    if kind == "sink counter":
        return SINK_NOUNS.get(room_name, ("sink counter", "sink"))
    if kind == "counter" and room_name != "kitchen":
        return ("counter", "countertop")
    return RECEPTACLE_NOUNS.get(kind, (kind,))


def room_words(name: str) -> tuple[str, ...]:
    return ROOM_WORDS.get(name, (name,))


# -- sentence shapes ---------------------------------------------------------------------------------------
# (text, verb takes a source: the target may say "from the table" / "off the table")
SHAPES: tuple[tuple[str, bool], ...] = (
    # one clause
    ("Bring {t} to {r}.", True), ("Take {t} to {r}.", True), ("Carry {t} over to {r}.", True),
    ("Move {t} onto {r}.", True), ("Put {t} on {r}.", False), ("Place {t} on top of {r}.", False),
    ("Set {t} down on {r}.", False), ("Drop off {t} at {r}.", False), ("Relocate {t} to {r}.", True),
    ("Transfer {t} to {r}.", True), ("Shift {t} over to {r}.", True), ("Deliver {t} to {r}.", True),
    ("Move {t} over to {r}.", True), ("Take {t} over to {r}.", True), ("Put {t} onto {r}.", False),
    ("Bring {t} over to {r}.", True), ("Carry {t} to {r}.", True), ("Place {t} onto {r}.", False),
    ("Leave {t} on {r}.", False), ("Stick {t} on {r}.", False),
    # two clauses
    ("Fetch {t} and bring it to {r}.", True), ("Grab {t} and put it on {r}.", True),
    ("Pick up {t} and place it on {r}.", True), ("Take {t} and leave it on {r}.", True),
    ("Go get {t} and set it on {r}.", True), ("Get {t} and drop it off at {r}.", True),
    ("Grab {t}, then put it down on {r}.", True), ("Pick {t} up and move it to {r}.", True),
    ("Find {t} and carry it to {r}.", True), ("Take {t}, carry it over to {r} and leave it there.", True),
    ("Grab {t} and set it down on {r}.", True), ("Pick up {t}, then bring it over to {r}.", True),
    ("Go and fetch {t}, then place it on {r}.", True), ("Get {t} and take it to {r}.", True),
    # passive and "goes on"
    ("{t} should be put on {r}.", False), ("{t} needs to go on {r}.", False),
    ("{t} has to be moved to {r}.", False), ("{t} should go onto {r}.", False),
    ("{t} ought to be on {r}.", False), ("{t} belongs on {r}, could you move it there?", False),
    ("{t} needs to be taken to {r}.", False), ("{t} should be placed on {r}.", False),
    ("{t} goes on {r}.", False), ("{t} must be brought over to {r}.", False),
    # wishes
    ("I'd like {t} on {r}.", False), ("I need {t} on {r}.", False), ("I want {t} moved to {r}.", False),
    ("I would like {t} brought over to {r}.", False), ("I'd love it if you could put {t} on {r}.", False),
    ("It would be great if you could move {t} to {r}.", True),
    ("I'd appreciate it if you put {t} on {r}.", False), ("I want you to take {t} to {r}.", True),
    ("I'd like you to bring {t} over to {r}.", True),
    # questions
    ("Could you bring {t} to {r}?", True), ("Can you put {t} on {r}?", False),
    ("Would you mind moving {t} to {r}?", True), ("Could you please take {t} over to {r}?", True),
    ("Will you carry {t} to {r}?", True), ("Can you grab {t} and put it on {r}?", True),
    ("Would you be able to move {t} onto {r}?", True), ("Could you go and fetch {t} and leave it on {r}?", True),
    ("Could {t} go on {r}, please?", False), ("Can {t} be moved to {r}?", False),
    ("Do you think you could take {t} to {r}?", True),
    # please, let's, make sure, other openings
    ("Please bring {t} to {r}.", True), ("Please put {t} on {r}.", False), ("Please move {t} over to {r}.", True),
    ("Kindly take {t} to {r}.", True), ("Let's put {t} on {r}.", False), ("Make sure {t} ends up on {r}.", False),
    ("Time to move {t} to {r}.", True),
    # left dislocation and two sentences with a pronoun
    ("See {t}? Please take it to {r}.", False), ("There's {t}; bring it to {r}.", False),
    ("{t}: could you put it on {r}?", False), ("Do you see {t}? Move it to {r}.", False),
    # more verbs people use
    ("Pop {t} on {r}.", False), ("Ferry {t} over to {r}.", True), ("Lug {t} across to {r}.", True),
    ("Haul {t} over to {r}.", True), ("Stash {t} on {r}.", False), ("Position {t} on {r}.", False),
    ("Rest {t} on {r}.", False), ("Could you pop {t} onto {r}?", False), ("Tote {t} to {r}.", True),
    ("Remove {t} and put it on {r}.", True), ("Clear away {t} and move it to {r}.", True),
    ("Go fetch {t} and drop it onto {r}.", True), ("I'd be grateful if you could take {t} to {r}.", True),
    ("Would it be possible to move {t} to {r}?", True), ("Is it possible for you to bring {t} over to {r}?", True),
    ("Mind taking {t} over to {r}?", True), ("How about moving {t} onto {r}?", True),
    ("Why don't you put {t} on {r}?", False), ("Your next job: take {t} to {r}.", True),
    ("Next task: bring {t} over to {r}.", True), ("Could you swing by and grab {t}, then drop it on {r}?", True),
    ("{t} can go on {r}.", False), ("I'd like {t} put on {r}.", False), ("I need you to carry {t} to {r}.", True),
    ("Be a dear and put {t} on {r}.", False), ("Do me a favour and take {t} to {r}.", True),
    ("Help me out by moving {t} to {r}.", True), ("Go ahead and place {t} on {r}.", False),
    ("Feel free to move {t} over to {r}.", True), ("Try to put {t} onto {r}.", False),
    ("Could you possibly carry {t} to {r}?", True), ("Would you please set {t} down on {r}?", False),
    ("Will you please bring {t} to {r}?", True), ("Slide {t} off and take it to {r}.", False),
    ("Collect {t} and deposit it on {r}.", True), ("Retrieve {t} and bring it to {r}.", True),
    ("Hurry and fetch {t}, then leave it on {r}.", True), ("I'm asking you to move {t} to {r}.", True),
)
TEMPLATES = tuple(s for s, _ in SHAPES)
_IMPERATIVE = {"Bring", "Take", "Carry", "Move", "Put", "Place", "Set", "Relocate", "Transfer", "Shift",
               "Deliver", "Leave", "Fetch", "Grab", "Pick", "Get", "Find", "Pop", "Ferry", "Lug", "Haul", "Stash",
               "Position", "Rest", "Tote", "Remove", "Collect", "Retrieve", "Stick"}  # kept for readers of the old name
# A shape that puts the destination right after the target with a placement preposition ("put {t} on {r}")
# reads as nonsense when the target phrase itself ends in a relation ("put the mug on the table on the
# shelf"): such targets take the other shapes.
_DIRECT = re.compile(r"\{t\}(?:\s+\w+)?\s+(?:on|on top of|at|in)\s+\{r\}")

ADVERBS = ("Carefully", "Gently", "Quickly", "Slowly", "Calmly", "Neatly", "Safely", "Quietly", "Promptly",
           "Swiftly", "Delicately", "Cautiously", "Immediately", "Just", "Simply", "Now", "Kindly", "Steadily")
OPENERS = ("Hey, ", "Okay, ", "Robot, ", "When you get a chance, ", "If you don't mind, ",
           "Whenever you have a minute, ", "Quick favour: ", "Sorry to bother you, but ", "One more thing: ",
           "If it's not too much trouble, ", "Alright, ", "So, ", "Hi there, ", "Excuse me, ", "Good morning! ",
           "Hello! ", "Listen, ", "Right, ", "Before you do anything else, ", "While you're at it, ",
           "Oh, and ", "First of all, ", "Whenever you're ready, ", "Hey buddy, ", "Good evening! ", "Morning! ",
           "Um, ", "Well, ", "Actually, ", "By the way, ", "Just so you know, ", "If you could, ",
           "Once you've finished charging, ", "When you're back, ", "Another small thing: ", "Next up: ",
           "Hey there, ", "Sorry, ", "Honestly, ", "Pretty please, ", "Urgently: ")
CLOSERS = (" for me", " when you get a chance", " if you can", ", please", " please", " when you have a moment",
           " as soon as you can", " right away", " at some point today", " whenever you're free",
           " if that's okay", " if possible", " carefully", " gently", " quickly", " without dropping it",
           " before lunch", " before the evening", " when you're done with your current task", " soon",
           " when you have time", " later today", " now, please", " if you would", " slowly", " neatly", " safely",
           " quietly", " promptly", " straight away", " in a bit", " once you're free", " if you have a second",
           " before you forget", " while I'm out", " this time", " again", " one more time",
           " when you're not busy", " if you've got a minute", " at your convenience", " without rushing",
           " before the guests arrive", " before bedtime", " ahead of dinner", " by this evening", " as a favour",
           " when convenient", " at the earliest opportunity", " whenever suits you", " before I get back",
           " while the kettle boils", " during your next round", " before midnight", " whenever")
REASONS_GENERIC = ("Thanks!", "Thank you.", "Thanks a lot.", "Much appreciated.", "Cheers.", "You're a star.",
                   "Thanks so much.", "You're the best.", "Lovely, thank you.", "Brilliant, thanks.",
                   "I owe you one.", "That would be wonderful.", "No rush.", "There's no hurry.",
                   "It's fairly urgent.", "I'm trying to tidy up.", "I keep forgetting where I put things.",
                   "I want the place to look neat.", "It would really help me out.",
                   "I'm busy with something else right now.", "I can't reach it myself.",
                   "My hands are full at the moment.", "That's where it should be.",
                   "I'm rearranging things a little.", "It looks better there.", "My back is sore today.",
                   "I'm on the phone right now.", "I just sat down.", "I'm running late.",
                   "I'll check on it when I get home.", "Appreciate it.", "You're a lifesaver.",
                   "Thanks in advance.", "Many thanks.", "Ta.", "Nice one.", "Fantastic.", "Perfect, thanks.",
                   "I'm tidying before the inspection.", "We're selling the house soon.",
                   "The cleaners arrive on Tuesday.", "I sprained my wrist.", "I'm recovering from surgery.",
                   "My knee is playing up.", "I'm stuck on a conference call.", "I'm elbow-deep in paperwork.",
                   "I'm expecting a parcel.", "I'd rather not forget.", "It's driving me mad.",
                   "The house feels cluttered.", "Spring cleaning, you know.")
# Reasons built from parts: they speak of the speaker's day, never of the scene.
VISITORS = ("my sister", "my brother", "my mother", "my father", "my grandmother", "my grandfather", "my aunt",
            "my uncle", "my cousin", "our neighbour", "my boss", "my best friend", "our landlord", "a colleague",
            "my nephew", "my niece", "the babysitter", "the plumber", "an old school friend", "my godmother",
            "the electrician", "my flatmate's girlfriend", "a delivery driver", "my stepdaughter", "my great aunt",
            "the piano teacher", "our vicar", "my physiotherapist", "the estate agent", "my fiancee",
            "the gardener", "my godson", "a journalist")
WHEN = ("tonight", "this evening", "tomorrow", "tomorrow morning", "this afternoon", "later today",
        "on Saturday", "on Sunday", "on Monday", "on Friday", "this weekend", "in an hour", "after lunch",
        "before dinner", "around noon", "at six", "at half past seven", "in twenty minutes", "next Tuesday",
        "on Wednesday", "first thing on Thursday", "right after breakfast", "at midday", "shortly")
ACTIVITIES = ("cooking dinner", "baking a cake", "vacuuming the floors", "mopping", "doing the laundry",
              "ironing shirts", "dusting the furniture", "sweeping up", "studying for an exam",
              "working from home", "writing a report", "practising guitar", "exercising", "stretching",
              "meditating", "knitting a scarf", "sewing on a button", "packing for a trip", "unpacking groceries",
              "wrapping presents", "sorting the mail", "paying some bills", "hosting a party",
              "having a video call", "decorating for a birthday", "folding towels", "polishing the silverware",
              "making soup", "preparing breakfast", "grading homework", "feeding the cat", "walking the dog",
              "watering the plants", "changing the bedsheets", "fixing a squeaky hinge", "assembling a bookcase",
              "answering emails", "planning a holiday", "repotting a cactus", "cleaning the windows",
              "washing the car", "doing yoga", "painting a picture", "learning Spanish", "recording a podcast",
              "drafting a letter", "making pancakes", "brewing kombucha", "rehearsing a speech",
              "defrosting the freezer", "hanging up curtains", "building a jigsaw puzzle", "tuning my bicycle",
              "bathing the baby", "grooming the dog", "chopping onions", "roasting a chicken", "marinating tofu",
              "steaming dumplings", "revising for finals", "translating a document", "editing a video",
              "filing my taxes", "updating my laptop", "shovelling snow", "raking leaves", "mowing the lawn",
              "organising the garage", "scrubbing the bathtub", "descaling the kettle", "sharpening knives",
              "writing birthday cards", "calling the bank", "booking flights", "stitching a quilt",
              "sanding a chair", "varnishing a stool", "crocheting mittens", "juggling three deadlines",
              "composing a song", "sketching portraits", "babysitting twins", "interviewing candidates",
              "pickling cucumbers", "kneading dough", "whisking eggs", "grilling sausages", "toasting bagels",
              "blending a milkshake", "decluttering the attic", "replacing a lightbulb", "unclogging a drain",
              "rearranging photo albums", "labelling storage jars", "restringing a violin", "cycling to work",
              "jogging around the block", "swimming laps", "playing chess online", "bird watching",
              "solving a crossword")
PLACES = ("supermarket", "dentist", "airport", "railway station", "cinema", "bakery", "pharmacy",
          "post office", "library", "park", "beach", "hairdresser", "bank", "farmers market", "garden centre",
          "swimming pool", "concert", "football practice", "doctor's", "gym", "museum", "hospital",
          "hardware store", "bookshop", "vet", "optician", "laundrette", "butcher", "florist", "zoo",
          "theatre", "stadium", "bowling alley", "town hall", "dry cleaner", "car wash")
HOBBIES = ("pottery", "origami", "calligraphy", "woodwork", "embroidery", "astronomy", "photography",
           "beekeeping", "archery", "fencing", "karate", "ballet", "salsa", "snooker", "badminton", "volleyball",
           "rugby", "cricket", "hockey", "skateboarding", "surfing", "climbing", "rowing", "sailing")
FEELINGS = ("tired", "exhausted", "a bit lazy", "sleepy", "unwell", "achy", "overwhelmed", "dizzy",
            "under the weather", "worn out", "stressed", "rather busy", "jet-lagged", "sore", "grumpy", "wobbly",
            "forgetful", "drained", "feverish", "clumsy")
REASONS_THERE = ("I left it there this morning.", "It doesn't belong there.", "It's in the way over there.",
                 "Somebody left it there yesterday.", "I forgot it there last night.")
REASONS_BY_CATEGORY = {
    "mug": ("I want to make some coffee.", "I'd like a cup of tea later.", "I fancy a hot chocolate.",
            "It's my favourite one."),
    "cup": ("I'd like a drink of water.", "I'm getting thirsty.", "I want some juice.", "I'll rinse it later."),
    "bowl": ("I want to have some cereal.", "I'm making a salad.", "I'm serving popcorn tonight.",
             "I need it for the soup."),
    "apple": ("I fancy a healthy snack.", "I'm a bit hungry.", "I want to slice it for lunch.",
              "I'm baking a crumble."),
    "bottle": ("I'm thirsty.", "I want to refill it.", "I'm taking it to the gym.", "It needs recycling."),
    "jar": ("I need it for cooking.", "I want to fill it with cookies.", "I'm making jam.",
            "I'm storing spices in it."),
    "box": ("I'm packing up some things.", "I need to store some stuff in it.", "I'm mailing a parcel.",
            "I'm sorting old photos."),
    "book": ("I want to keep reading it.", "I'm halfway through it.", "I'd like to read before bed.",
             "I have to return it to the library.", "My book club meets soon."),
    "can": ("It goes out with the recycling.", "I want to open it at lunch.", "I need it for the recipe.",
            "It's for the picnic."),
    "ball": ("The kids want to play with it.", "We're going outside to play later.", "The puppy loves it.",
             "It keeps rolling around."),
    "toy block": ("The kids left it lying around.", "I'm tidying up the toys.", "My toddler is building a tower.",
                  "Someone might step on it."),
    "remote control": ("I want to watch a film.", "The match starts soon.", "My show is about to begin.",
                       "I can never find it."),
    "plate": ("I'm setting up for dinner.", "We're eating soon.", "I'm serving sandwiches.",
              "I need it for the cake."),
    "candle": ("I'd like to light it this evening.", "We're having a quiet dinner tonight.",
               "It smells of vanilla.", "It's for a romantic evening."),
    "sponge": ("I need to wipe up a spill.", "I'm doing the dishes later.", "I'm scrubbing the pans.",
               "It should dry out."),
    "phone": ("I'm expecting a call.", "I need to check my messages.", "I need to call my sister.",
              "My alarm is set on it.", "I'm waiting for a text."),
    "banana": ("I want it for breakfast.", "I'll eat it after my workout.", "I'm making a smoothie.",
               "It's getting ripe."),
    "vase": ("I just bought some flowers.", "I'd like to put some tulips in it.", "I'm arranging roses.",
             "It was a wedding present."),
}
REASONS_BY_KIND = {
    "bed": ("I'm going to bed soon.", "I'm having a lie-in tomorrow."),
    "sofa": ("I'm going to relax there later.", "I'm watching a movie tonight."),
    "desk": ("I'm working there this afternoon.", "I have a deadline."),
    "dining table": ("We're about to eat.", "Dinner is almost ready."),
    "coffee table": ("Guests are coming over.", "We're playing board games later."),
    "nightstand": ("I want it within reach tonight.", "I like having it close when I wake up."),
    "counter": ("I'm cooking in a bit.", "I'm prepping vegetables."),
    "table": ("I'll sit there in a minute.", "I'm going to have a snack."),
    "tv stand": ("That's where we keep such things.",), "washing machine": ("I'm doing laundry anyway.",),
    "shelf": ("I'm organising the shelves.", "That's the obvious spot."), "cabinet": ("I like things put away.",
              "Out of sight, out of mind."),
    "dresser": ("I'm getting dressed there.", "I'm sorting my wardrobe."),
    "sink counter": ("I'm washing up.", "I'm brushing my teeth shortly."),
}


# -- clauses -------------------------------------------------------------------------------------------------
def min_pixels(spec: WorldSpec, entity_id: str) -> int:
    return RECEPTACLE_MIN_PIXELS if entity_id.startswith("rec") else OBJECT_MIN_PIXELS


@dataclass(frozen=True)
class Clause:
    """One part of a referring expression: where it goes, its words and which entities it admits.

    `value` is the attribute value (colour name, ...) or, for relations, the relation kind; `uses` lists the
    other (slot, value) pairs a relation's words need ("on the white table" uses ("colour", "white"));
    `variants` are surface forms that say the same thing (default: `words`)."""

    slot: str  # "size" | "colour" | "material" | "relation"
    words: str
    admits: Callable[[object], bool]
    value: str = ""
    uses: tuple[tuple[str, str], ...] = ()  # slots qualified by whose: ("receptacle.colour", "white")
    variants: tuple[str, ...] = field(default=())
    group: str = ""  # clauses of one group exclude each other; default: the slot (attributes), first word
    of: str = ""  # whose attribute ("object" | "receptacle"); "" for relations


def _attr(slot: str, value: str, admits, variants: tuple[str, ...], of: str) -> Clause:
    return Clause(slot, value, admits, value=value, variants=variants, of=of)


def _rel(kind: str, words: str, admits, variants: Iterable[str], uses=(), group: str = "") -> Clause:
    return Clause("relation", words, admits, value=kind, uses=tuple(uses), variants=tuple(variants),
                  group=group)


def _door_points(spec: WorldSpec) -> list[tuple[tuple[float, float], str, str]]:
    """(door centre, room id west, room id east) for each door between rooms."""
    from worlds.generator import doors

    out = []
    rooms = sorted(spec.rooms, key=lambda r: r.x0)
    for x, y in doors(spec.rooms, spec.walls):
        west = [r for r in rooms if r.x1 <= x + 0.2]
        east = [r for r in rooms if r.x0 >= x - 0.2]
        if west and east:
            out.append(((x, y), west[-1].id, east[0].id))
    return out


def _near_door(rec: Receptacle, door: tuple[float, float]) -> bool:
    fp = rec.footprint
    dx = max(fp[0] - door[0], 0.0, door[0] - fp[2])
    dy = max(fp[1] - door[1], 0.0, door[1] - fp[3])
    return math.hypot(dx, dy) <= NEAR_DOOR


def _room_variants(spec: WorldSpec, room_id: str) -> list[str]:
    """'in the kitchen', 'in the lounge', 'in the room with the bed' (a furniture kind no other room has)."""
    room = spec.room(room_id)
    out = [f"{p} the {w}" for p in ROOM_PREPS for w in room_words(room.name)]
    if len(spec.rooms) > 1:
        kinds = Counter(r.kind for r in spec.receptacles)
        here = sorted({r.kind for r in spec.receptacles if r.room == room_id})
        for k in here:
            if kinds[k] == sum(1 for r in spec.receptacles if r.room == room_id and r.kind == k):
                out += [f"in the room with the {n}" for n in receptacle_nouns(k, room.name)[:1]]
    return out


def object_clauses(spec: WorldSpec, obj: WorldObject) -> list[Clause]:
    recs = {r.id: r for r in spec.receptacles}
    rooms = {r.id: r for r in spec.rooms}
    rec = recs[obj.on]
    rnouns = receptacle_nouns(rec.kind, rooms[rec.room].name)
    noun = obj.category

    def on_variants(mods: tuple[str, ...]) -> list[str]:
        out = [f"{p} the {m}{n}" for p in SUPPORT_PREPS for m in mods for n in rnouns]
        return out + [f"{p} the {m}{n}" for p in SOURCE_PREPS for m in mods for n in rnouns]

    out = [
        _attr("colour", obj.colour, lambda o, c=obj.colour: o.colour == c, colour_words(obj.colour), "object"),
        _attr("material", obj.material, lambda o, m=obj.material: o.material == m,
              material_words(obj.material, noun), "object"),
        _attr("size", obj.size, lambda o, s=obj.size: o.size == s, SIZE_WORDS.get(obj.size, (obj.size,)),
              "object"),
        _rel("support", f"on the {rec.colour} {rec.kind}",
             lambda o, k=rec.kind, c=rec.colour: recs[o.on].kind == k and recs[o.on].colour == c,
             on_variants(tuple(f"{w} " for w in colour_words(rec.colour))), uses=(("receptacle.colour", rec.colour),),
             group="on"),
        _rel("support", f"on the {rec.material} {rec.kind}",
             lambda o, k=rec.kind, m=rec.material: recs[o.on].kind == k and recs[o.on].material == m,
             on_variants(tuple(f"{w} " for w in material_words(rec.material, rec.kind))),
             uses=(("receptacle.material", rec.material),), group="on"),
        _rel("support", f"on the {rec.kind}", lambda o, k=rec.kind: recs[o.on].kind == k, on_variants(("",)),
             group="on"),
        _rel("room", f"in the {rooms[obj.room].name}", lambda o, r=obj.room: o.room == r,
             _room_variants(spec, obj.room), group="in"),
    ]
    # Relations to a look-alike ("the mug next to the mug") are legal but read badly: other categories only.
    neighbours = [o for o in spec.objects if o.on == obj.on and o.id != obj.id and o.category != obj.category]
    for n in neighbours:
        d = math.dist(obj.position[:2], n.position[:2])
        named = [f"{c} {w}" for c in colour_words(n.colour) for w in object_nouns(n.category)]
        if d <= NEAR:
            out.append(_rel("neighbour", f"next to the {n.colour} {n.category}",
                            lambda o, c=n.colour, k=n.category: _has_neighbour(spec, o, k, c, None),
                            [f"{p} the {x}" for p in NEXT_PREPS for x in named], uses=(("object.colour", n.colour),),
                            group="next"))
        lx_obj, _ = rec.to_local(*obj.position[:2])
        lx_n, _ = rec.to_local(*n.position[:2])
        # Facing the furniture from the room (looking along its local -y), the viewer's left is local +x.
        for side, ok in (("left", lx_obj > lx_n + SIDE_MARGIN), ("right", lx_obj < lx_n - SIDE_MARGIN)):
            if ok:
                preps = (f"to the {side} of", f"to the {side} of", f"{side} of",
                         f"on the {side} of", f"just to the {side} of")
                out.append(_rel("side", f"to the {side} of the {n.colour} {n.category}",
                                lambda o, c=n.colour, k=n.category, s=side: _has_neighbour(spec, o, k, c, s),
                                [f"{p} the {x}" for p in preps for x in named], uses=(("object.colour", n.colour),),
                                group="to"))
    return out


def _has_neighbour(spec: WorldSpec, o: WorldObject, category: str, colour: str, side: str | None) -> bool:
    rec = spec.receptacle(o.on)
    for n in spec.objects:
        if n.id == o.id or n.on != o.on or n.category != category or n.colour != colour:
            continue
        if side is None:
            if math.dist(o.position[:2], n.position[:2]) <= NEAR:
                return True
            continue
        lx_o, _ = rec.to_local(*o.position[:2])
        lx_n, _ = rec.to_local(*n.position[:2])
        if (side == "left" and lx_o > lx_n + SIDE_MARGIN) or (side == "right" and lx_o < lx_n - SIDE_MARGIN):
            return True
    return False


def receptacle_clauses(spec: WorldSpec, rec: Receptacle) -> list[Clause]:
    rooms = {r.id: r for r in spec.rooms}
    out = [
        _attr("colour", rec.colour, lambda r, c=rec.colour: r.colour == c, colour_words(rec.colour), "receptacle"),
        _attr("material", rec.material, lambda r, m=rec.material: r.material == m,
              material_words(rec.material, rec.kind), "receptacle"),
        _attr("size", rec.size, lambda r, s=rec.size: r.size == s, SIZE_WORDS.get(rec.size, (rec.size,)),
              "receptacle"),
        _rel("room", f"in the {rooms[rec.room].name}", lambda r, ro=rec.room: r.room == ro,
             _room_variants(spec, rec.room), group="in"),
    ]
    for other in spec.receptacles:
        if other.id != rec.id and other.kind != rec.kind and _gap(rec, other) <= NEAR_FURNITURE:
            nouns = receptacle_nouns(other.kind, rooms[other.room].name)
            out.append(_rel("furniture", f"next to the {other.kind}",
                            lambda r, k=other.kind: any(x.kind == k and x.id != r.id
                                                        and _gap(r, x) <= NEAR_FURNITURE
                                                        for x in spec.receptacles),
                            [f"{p} the {n}" for p in NEXT_PREPS for n in nouns], group="next"))
    doors = _door_points(spec)
    if any(_near_door(rec, d) for d, _, _ in doors):
        out.append(_rel("door", "near the door", lambda r: any(_near_door(r, d) for d, _, _ in doors),
                        [f"{p} the {d}" for p in ("near", "by", "close to", "next to") for d in ("door", "doorway")],
                        group="door"))
        for d, west, east in doors:
            if _near_door(rec, d):
                other = spec.room(east if rec.room == west else west).name
                out.append(_rel("door", f"near the door to the {other}",
                                lambda r, d=d: _near_door(r, d),
                                [f"{p} the door to the {w}" for p in ("near", "by", "close to")
                                 for w in room_words(other)], group="door"))
    return out


def _gap(a: Receptacle, b: Receptacle) -> float:
    fa, fb = a.footprint, b.footprint
    dx = max(fb[0] - fa[2], fa[0] - fb[2], 0.0)
    dy = max(fb[1] - fa[3], fa[1] - fb[3], 0.0)
    return math.hypot(dx, dy)


def _group(clause: Clause) -> str:
    """Clauses of one group exclude each other: one colour, one size, one material, one relation per kind."""
    if clause.slot != "relation":
        return clause.slot
    return clause.group or clause.words.split()[0]


def allowed(clause: Clause, slots: Iterable[str] | Mapping[str, Iterable[str] | None] | None) -> bool:
    """Whether `clause` may be used under the slot restriction `slots` (see the module docstring)."""
    if slots is None:
        return True
    spec = slots if isinstance(slots, Mapping) else {s: None for s in slots}
    own = f"{clause.of}.{clause.slot}" if clause.of else clause.slot
    for slot, value in ((own, clause.value), *clause.uses):
        key = slot if slot in spec else slot.rpartition(".")[2]  # "object.colour", else plain "colour"
        if key not in spec:
            return False
        values = spec[key]
        if values is not None and value not in set(values):
            return False
    return True


def render_phrase(noun: str, clauses: list[Clause]) -> str:
    """Canonical words: 'the' + size + colour + material + noun + relations, in that order."""
    order = {"size": 0, "colour": 1, "material": 2}
    adjectives = sorted((c for c in clauses if c.slot in order), key=lambda c: order[c.slot])
    relations = [c.words for c in clauses if c.slot == "relation"]
    words = ["the", *(c.words for c in adjectives), noun]
    phrase = " ".join(words)
    if relations:
        phrase += " " + " and ".join(relations)
    return phrase


def _pick(rng: np.random.Generator, options):
    options = list(options)
    return options[int(rng.integers(len(options)))]


def realise(rng: np.random.Generator, nouns: tuple[str, ...], clauses: list[Clause], source: bool = False) -> str:
    """One surface form of a clause set: synonyms for the noun and each clause, 'from the table' only when
    the sentence's verb takes a source. The canonical adjective order (size, colour, material) stays."""
    order = {"size": 0, "colour": 1, "material": 2}
    adjectives = sorted((c for c in clauses if c.slot in order), key=lambda c: order[c.slot])
    words = ["the", *(_pick(rng, c.variants or (c.words,)) for c in adjectives), _pick(rng, nouns)]
    relations = []
    for c in (c for c in clauses if c.slot == "relation"):
        variants = list(c.variants or (c.words,))
        plain = [v for v in variants if not v.startswith(("from ", "off "))]
        if not source or not plain or rng.random() < 0.6 or relations:
            variants = plain or variants
        if relations:  # "and that is on ..." reads badly after the first relation
            variants = [v for v in variants if not v.startswith(("that", "which"))] or variants
        relations.append(_pick(rng, variants))
    phrase = " ".join(words)
    if relations:
        phrase += " " + " and ".join(relations)
    return phrase


def refer(rng: np.random.Generator, noun: str, target, candidates: list, clauses: list[Clause],
          max_clauses: int = 3, slots=None) -> tuple[str, list[Clause]] | None:
    """The shortest (then randomly chosen) clause set that admits `target` and no other candidate.

    Candidates are the entities sharing the noun (same category or kind). Sometimes one redundant
    attribute is added, as people do ("the red ceramic mug" where "the red mug" would do). Only clauses
    `allowed` under `slots` are used. Returns the canonical phrase and the clauses."""
    clauses = [c for c in clauses if allowed(c, slots)]
    others = [c for c in candidates if c.id != target.id]
    if not others:
        base: list[Clause] = []
        extra = [c for c in clauses if c.slot != "relation"]
        if extra and rng.random() < 0.5:
            base = [extra[int(rng.integers(len(extra)))]]
        return render_phrase(noun, base), base
    order = list(rng.permutation(len(clauses)))
    shuffled = [clauses[i] for i in order]
    for size in range(1, max_clauses + 1):
        for combo in map(list, itertools.combinations(shuffled, size)):
            groups = [_group(c) for c in combo]
            if len(set(groups)) < len(groups):  # "the red blue mug", "on the table and on the white table"
                continue
            if not all(c.admits(target) for c in combo):
                continue
            if any(all(c.admits(o) for c in combo) for o in others):
                continue
            unused = [c for c in clauses if c.slot != "relation" and _group(c) not in groups]
            if unused and rng.random() < 0.25:
                combo = combo + [unused[int(rng.integers(len(unused)))]]
            return render_phrase(noun, combo), combo
    return None


def ground_truth(exploration: Exploration, entity_id: str, threshold: int) -> tuple[list[str], str | None]:
    """Images that truly show the entity (sorted ids) and the best one (most pixels, then smallest id)."""
    shown = [(im.visible.get(entity_id, 0), im.image_id) for im in exploration.images
             if im.visible.get(entity_id, 0) >= threshold]
    if not shown:
        return [], None
    best = min(shown, key=lambda t: (-t[0], t[1]))[1]
    return sorted(i for _, i in shown), best


# -- sentences -----------------------------------------------------------------------------------------------
def _sentence(rng: np.random.Generator, shape: str, t: str, r: str, obj: WorldObject, rec: Receptacle,
              target_has_support: bool) -> str:
    """Fill a shape and dress it: an opener, a closer before the end mark, a reason sentence after it."""
    body = shape.format(t=t, r=r)
    if shape.split()[0] in _IMPERATIVE and rng.random() < 0.15:
        body = f"{_pick(rng, ADVERBS)} {body[0].lower()}{body[1:]}"
    body = body[0].upper() + body[1:]
    if rng.random() < 0.1:
        opener = _pick(rng, OPENERS)
        if not opener.endswith("! ") and not body.startswith(("I ", "I'")):
            body = body[0].lower() + body[1:]
        body = opener + body
    # A closer goes before the first sentence's end mark, never into "... to {r} and leave it there".
    if rng.random() < 0.15 and "?" not in body[:-1] and ";" not in body and "there" not in body:
        closer = _pick(rng, CLOSERS)
        if body.endswith("?") and closer in (" carefully", " gently", " quickly"):
            closer = " for me"
        body = body[:-1] + closer + body[-1]
    if rng.random() < 0.18:
        pools = [REASONS_GENERIC, REASONS_BY_CATEGORY.get(obj.category, ()), REASONS_BY_KIND.get(rec.kind, ())]
        made = (f"{_pick(rng, VISITORS).capitalize()} is coming over {_pick(rng, WHEN)}.",
                f"I'm {_pick(rng, ACTIVITIES)} {_pick(rng, WHEN)}.", f"I'll be {_pick(rng, ACTIVITIES)} soon.",
                f"I'm heading out to the {_pick(rng, PLACES)} {_pick(rng, WHEN)}.",
                f"I'm feeling {_pick(rng, FEELINGS)} today.",
                f"I have {_pick(rng, HOBBIES)} class {_pick(rng, WHEN)}.")
        pools.append(made)
        if target_has_support:
            pools.append(REASONS_THERE)
        pools = [p for p in pools if p]
        body += " " + _pick(rng, _pick(rng, pools))
    return body


def make_instructions(spec: WorldSpec, exploration: Exploration, seed: int, count: int = DEFAULT_COUNT,
                      lookalike_bias: float = 0.85, slots=None) -> dict:
    """Up to `count` instructions for the world: distinct (target, receptacle) pairs, the target not
    already on the receptacle, every visible object a possible target and several receptacles per target.

    Pairs are dealt in rounds (each target once per round, in an order that puts targets with look-alikes
    first with probability `lookalike_bias`; each round a target gets a receptacle it has not had, with
    look-alike kinds preferred and rarely used receptacles first), so a world with few objects still
    reaches `count` when it has the pairs; when it has fewer, all of them are used and `stats["short"]`
    says so. `slots` restricts the clauses (see the module docstring)."""
    rng = np.random.default_rng(seed)
    objects = list(spec.objects)
    rooms = {r.id: r for r in spec.rooms}
    visible_objects = [o for o in objects if ground_truth(exploration, o.id, OBJECT_MIN_PIXELS)[0]]
    visible_recs = [r for r in spec.receptacles if ground_truth(exploration, r.id, RECEPTACLE_MIN_PIXELS)[0]]
    rng.shuffle(visible_objects)

    def has_twin(e, key) -> bool:
        pool = objects if key == "category" else spec.receptacles
        return sum(getattr(x, key) == getattr(e, key) for x in pool) > 1

    twins = [o for o in visible_objects if has_twin(o, "category")]
    singles = [o for o in visible_objects if not has_twin(o, "category")]
    order = []
    while twins or singles:
        pool = twins if twins and (not singles or rng.random() < lookalike_bias) else singles
        order.append(pool.pop(0))
    obj_clauses = {o.id: object_clauses(spec, o) for o in order}
    rec_clauses = {r.id: receptacle_clauses(spec, r) for r in visible_recs}
    referable = {o.id for o in order
                 if refer(rng, o.category, o, [x for x in objects if x.category == o.category],
                          obj_clauses[o.id], slots=slots) is not None}
    referable_recs = {r.id for r in visible_recs
                      if refer(rng, r.kind, r, [x for x in spec.receptacles if x.kind == r.kind],
                               rec_clauses[r.id], slots=slots) is not None}
    order = [o for o in order if o.id in referable]
    recs = [r for r in visible_recs if r.id in referable_recs]
    pairs_possible = sum(1 for o in order for r in recs if r.id != o.on)
    had: dict[str, set[str]] = {o.id: set() for o in order}
    uses: Counter[str] = Counter()
    out = []
    while len(out) < count:
        progressed = False
        for obj in order:
            if len(out) >= count:
                break
            options = [r for r in recs if r.id != obj.on and r.id not in had[obj.id]]
            if not options:
                continue
            twin_opts = [r for r in options if has_twin(r, "kind")]
            pool = twin_opts if twin_opts and rng.random() < lookalike_bias else options
            fewest = min(uses[r.id] for r in pool)
            pool = [r for r in pool if uses[r.id] == fewest]
            rec = pool[int(rng.integers(len(pool)))]
            had[obj.id].add(rec.id)
            uses[rec.id] += 1
            progressed = True
            t = refer(rng, obj.category, obj, [o for o in objects if o.category == obj.category],
                      obj_clauses[obj.id], slots=slots)
            r = refer(rng, rec.kind, rec, [x for x in spec.receptacles if x.kind == rec.kind],
                      rec_clauses[rec.id], slots=slots)
            if t is None or r is None:  # refer found one before; a random draw cannot lose it
                continue
            has_relation = any(c.slot == "relation" for c in t[1])
            shapes = [i for i, (s, _) in enumerate(SHAPES) if not (has_relation and _DIRECT.search(s))]
            # Short shapes are what people say most often: weight by 1 / (shape words + 2).
            weights = np.array([1.0 / (len(words(SHAPES[i][0].format(t="", r=""))) + 2) for i in shapes])
            shape_id = shapes[int(rng.choice(len(shapes), p=weights / weights.sum()))]
            shape, source = SHAPES[shape_id]
            t_text = realise(rng, object_nouns(obj.category), t[1], source=source)
            r_text = realise(rng, receptacle_nouns(rec.kind, rooms[rec.room].name), r[1])
            sentence = _sentence(rng, shape, t_text, r_text, obj, rec,
                                 any(c.value == "support" for c in t[1]))
            t_imgs, t_best = ground_truth(exploration, obj.id, OBJECT_MIN_PIXELS)
            r_imgs, r_best = ground_truth(exploration, rec.id, RECEPTACLE_MIN_PIXELS)
            n = len(out)
            out.append({
                "id": f"{spec.world_id}_i{n:02d}",
                "instruction": sentence,
                "target_id": obj.id, "receptacle_id": rec.id,
                "target_phrase": t_text, "receptacle_phrase": r_text,
                "target_canonical": t[0], "receptacle_canonical": r[0],
                "target_clauses": [[c.slot, c.value, c.words] for c in t[1]],
                "receptacle_clauses": [[c.slot, c.value, c.words] for c in r[1]],
                "shape": shape_id,
                "target_label_image": t_best, "receptacle_label_image": r_best,
                "target_images": t_imgs, "receptacle_images": r_imgs,
            })
        if not progressed:
            break
    stats = {"requested": count, "made": len(out), "targets": len({i["target_id"] for i in out}),
             "visible_objects": len(visible_objects), "visible_receptacles": len(visible_recs),
             "pairs_possible": pairs_possible, "short": len(out) < count,
             "slots": _slots_dict(slots)}
    return {"schema": SCHEMA, "world_id": spec.world_id,
            "thresholds": {"object_min_pixels": OBJECT_MIN_PIXELS,
                           "receptacle_min_pixels": RECEPTACLE_MIN_PIXELS},
            "stats": stats, "instructions": out}


def rephrase(spec: WorldSpec, item: dict, seed: int) -> str:
    """Another sentence for a made instruction `item` (an instructions.json entry of `spec`): the same
    referring expressions (its stored clauses, so still unique in the world) in a new sentence shape, with
    other synonyms, opener and closer. Used where one task is given several times in different words (the
    paper protocol's repeated episodes). Raises ValueError when `item` does not fit `spec`."""
    objects = {o.id: o for o in spec.objects}
    recs = {r.id: r for r in spec.receptacles}
    obj, rec = objects.get(item.get("target_id")), recs.get(item.get("receptacle_id"))
    if obj is None or rec is None:
        raise ValueError(f"instruction {item.get('id')!r}: target or receptacle not in world {spec.world_id}")

    def stored(clauses: list[Clause], key: str) -> list[Clause]:
        wanted = {tuple(c) for c in item.get(key) or []}
        # one clause per key: two neighbours of one kind give the same clause twice
        found = list({(c.slot, c.value, c.words): c for c in clauses if (c.slot, c.value, c.words) in wanted}.values())
        if len(found) != len(wanted):
            raise ValueError(f"instruction {item.get('id')!r}: its {key} do not match world {spec.world_id}")
        return found

    t = stored(object_clauses(spec, obj), "target_clauses")
    r = stored(receptacle_clauses(spec, rec), "receptacle_clauses")
    rng = np.random.default_rng(seed)
    has_relation = any(c.slot == "relation" for c in t)
    shapes = [i for i, (sh, _) in enumerate(SHAPES) if not (has_relation and _DIRECT.search(sh))
              and i != item.get("shape")]
    shape, source = SHAPES[shapes[int(rng.integers(len(shapes)))]]
    rooms = {ro.id: ro for ro in spec.rooms}
    t_text = realise(rng, object_nouns(obj.category), t, source=source)
    r_text = realise(rng, receptacle_nouns(rec.kind, rooms[rec.room].name), r)
    return _sentence(rng, shape, t_text, r_text, obj, rec, any(c.value == "support" for c in t))


def _slots_dict(slots) -> dict | None:
    if slots is None:
        return None
    if isinstance(slots, Mapping):
        return {k: (sorted(v) if v is not None else None) for k, v in slots.items()}
    return {k: None for k in slots}


def words(text: str) -> list[str]:
    """The words an instruction counts as (lowercase letter runs, as the manifest statistics count them)."""
    return WORD.findall(text.lower())


def text_stats(docs: Iterable[dict]) -> dict:
    """Paper-style text statistics over instruction documents (`make_instructions` results or
    instructions.json): vocabulary size, mean length in words, sentence shapes used (of `len(SHAPES)`),
    instructions per world (min / mean / max) and the worlds that had fewer pairs than requested."""
    docs = list(docs)
    texts = [i["instruction"] for d in docs for i in d["instructions"]]
    lengths = [len(words(t)) for t in texts]
    per_world = [len(d["instructions"]) for d in docs]
    shapes = {i["shape"] for d in docs for i in d["instructions"] if "shape" in i}
    return {"worlds": len(docs), "instructions": len(texts),
            "vocabulary": len({w for t in texts for w in words(t)}), "total_words": sum(lengths),
            "mean_instruction_length": round(sum(lengths) / len(lengths), 2) if lengths else 0.0,
            "sentence_shapes_used": len(shapes), "sentence_shapes": len(SHAPES),
            "instructions_per_world": {"min": min(per_world, default=0), "max": max(per_world, default=0),
                                       "mean": round(sum(per_world) / len(per_world), 2) if per_world else 0.0},
            "worlds_short": sum(1 for d in docs if d.get("stats", {}).get("short"))}
