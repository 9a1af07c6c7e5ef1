"""Words and frames people use for assembly instructions, far wider than the templates.

The operator-language generator (:mod:`cell.core.language.operator`) draws from these lists to
train the learned instruction reader. Every list is split *by construction*: the entry at
position ``i`` is held out when ``i % HOLD_OUT_EVERY == HOLD_OUT_EVERY - 1`` (:func:`part`), so
a quarter of the verbs, nouns, colour words, relation words and sentence frames never appear in
training, and an evaluation on the ``"held_out"`` variety measures words and frames the reader
has never seen.

Nothing here is read at run time to decide what an instruction means: the reader is a learned
model; these lists only make its training sentences.
"""

from __future__ import annotations

from typing import Sequence, TypeVar

from cell.core.errors import ValidationError

HOLD_OUT_EVERY: int = 4
"""Every fourth entry of each list is kept out of training."""

VARIETIES: tuple[str, ...] = ("train", "held_out")
"""``"train"``: the training part of every list; ``"held_out"``: only entries kept out of training."""

T = TypeVar("T")


def check_variety(variety: str) -> str:
    """Return ``variety`` if it is one of :data:`VARIETIES`, else raise ValidationError."""
    if variety not in VARIETIES:
        raise ValidationError(f"unknown language variety {variety!r}; known: {', '.join(VARIETIES)}",
                              field="variety", value=variety)
    return variety


def part(items: Sequence[T], variety: str) -> tuple[T, ...]:
    """The entries of ``items`` in ``variety`` (a list shorter than :data:`HOLD_OUT_EVERY` is
    all training material, and its held-out part is the whole list)."""
    check_variety(variety)
    held = tuple(x for i, x in enumerate(items) if i % HOLD_OUT_EVERY == HOLD_OUT_EVERY - 1)
    if variety == "held_out":
        return held or tuple(items)
    return tuple(x for i, x in enumerate(items) if i % HOLD_OUT_EVERY != HOLD_OUT_EVERY - 1)


# --- blocks -------------------------------------------------------------------------------------

NOUNS: dict[str, tuple[str, ...]] = {
    "cube": ("cube", "box", "square block", "die", "cubic block", "square", "block cube", "dice",
             "small box", "cube block", "square piece", "chunk"),
    "bar": ("bar", "brick", "long block", "beam", "slab", "cuboid", "plank", "rectangular block",
            "long piece", "flat bar", "oblong", "rectangle"),
    "cylinder": ("cylinder", "round block", "drum", "can", "puck", "disc", "round piece", "barrel",
                 "tube", "roller", "disk", "round thing", "cyl", "round box", "round column", "cylindrical block"),
    "hole_block": ("block with the hole", "socket", "holed block", "receptacle", "block with a hole",
                   "hole block", "base with the hole", "square with a hole", "block that has a hole",
                   "piece with the hole", "block with the round hole", "holder", "hole box", "box with the hole",
                   "box with a hole", "holed box"),
    "peg": ("peg", "pin", "rod", "stick", "dowel", "post", "plug", "shaft", "little rod", "spike",
            "round stick", "pole"),
    "slot_block": ("block with the slot", "slotted block", "channel block", "u block",
                   "block with a groove", "grooved block", "slot block", "block with the channel",
                   "block with a slot", "notched block", "u-shaped block", "piece with the slot", "grooved box",
                   "slot box", "box with the groove", "notched box"),
    "tongue": ("tongue", "plate", "tab", "flat piece", "key", "blade", "fin", "thin plate",
               "tile", "flat plate", "wafer", "sheet"),
}
"""Nouns per block type (the first is canonical)."""

SHAPE_NOUNS: tuple[str, ...] = ("box", "block", "square block", "cube", "square", "piece", "base", "square base",
                                "square piece", "brick", "cube block", "big block")
"""Nouns for a block whose opening the preposition already names ("into the hole in the blue box")."""

GENERIC_NOUNS: tuple[str, ...] = ("block", "piece", "object", "one", "thing", "part", "item", "shape",
                                  "bit", "component", "lump", "brick thing")
"""Nouns that fit any block type."""

COLOR_WORDS: dict[str, tuple[str, ...]] = {
    "red": ("red", "crimson", "scarlet", "cherry red", "bright red", "dark red", "ruby", "tomato red"),
    "green": ("green", "lime", "emerald", "grass green", "dark green", "light green", "forest green", "leafy green"),
    "blue": ("blue", "navy", "royal blue", "dark blue", "cobalt", "light blue", "sky blue", "bluish"),
    "yellow": ("yellow", "golden", "lemon", "gold", "mustard", "bright yellow", "yellowish", "sunny yellow"),
    "purple": ("purple", "violet", "lilac", "magenta", "plum", "lavender", "dark purple", "mauve"),
    "orange": ("orange", "amber", "tangerine", "orangey", "bright orange", "dark orange", "pumpkin", "rust orange"),
    "white": ("white", "ivory", "cream", "off-white", "snow white", "pale", "whitish", "milky", "grey",
              "pale grey", "light grey", "greyish white"),
}
"""Colour words per colour name (shades a person might use for the rendered colour)."""

SIZE_WORDS: tuple[str, ...] = ("little", "small", "big", "large", "shiny", "short", "plain", "painted", "solid",
                               "tiny", "matte", "wooden", "plastic", "nice", "light", "smooth")
"""Adjectives that say nothing the reader transcribes (none of them hints at a shape)."""

SHAPE_WORDS: dict[str, tuple[str, ...]] = {
    "cube": ("square", "small square", "cubic", "little square", "boxy", "square-shaped", "compact square",
             "even-sided", "squat square", "chunky square", "cube-shaped", "blocky"),
    "bar": ("long", "long flat", "rectangular", "oblong", "long low", "wide flat", "elongated", "lengthy",
            "flat rectangular", "long wide", "brick-shaped", "flat"),
    "cylinder": ("round", "short round", "wide round", "fat round", "circular", "drum-shaped", "stubby round",
                 "squat round", "thick round", "round flat-topped", "disc-like", "chunky round"),
    "peg": ("tall thin", "pencil-thin", "stick-like", "tall skinny", "needle-thin", "tall slim", "rod-like",
            "pin-shaped", "tall narrow", "spindly", "thin tall", "pointy"),
    "tongue": ("flat thin", "thin flat", "upright flat", "slim flat", "wafer-thin", "edge-on", "thin upright",
               "paper-thin", "skinny flat", "slender flat", "thin", "flat upright"),
}
"""Words for a block's shape said before a noun ("the long flat box" is a bar, "the thin board"
a tongue): they name the type even where the noun does not."""

AMBIGUOUS_NOUNS: tuple[str, ...] = ("block", "piece", "box", "slab", "plate", "board", "thing", "shape",
                                    "part", "hunk", "object", "bit")
"""Nouns a person uses for blocks of several types: with a shape word the shape names the type."""

OPENING_DESCRIPTIONS: dict[str, tuple[str, ...]] = {
    "hole_block": ("with the round hole in its top", "with a hole in the top", "that has a hole in it",
                   "with the hole in it", "with a round hole", "with the hole on top",
                   "that has a round hole in the top", "with a hole drilled in it", "with an opening on top",
                   "with the round opening", "that has the hole", "with a hole through the top"),
    "slot_block": ("with the channel across it", "with the groove across it", "with the notch cut across its top",
                   "that has a groove running across it", "with the channel cut across it",
                   "with the line down the middle", "with the channel down its middle", "with a slot across the top",
                   "with a groove in it", "that has a slot in it", "with the notch in it", "with a cut across the top"),
}
"""What a block with an opening is said to have, after a shape noun ("the square block with the
round hole in its top")."""

POSTURES: tuple[str, ...] = ("turned sideways", "sitting crooked", "at a tilt", "sitting at a slant", "turned crooked",
                             "that is tilted", "lying diagonally", "at an angle", "set at an angle", "turned a bit",
                             "rotated a little", "sitting by itself")
"""How any block may sit, said after it: no attribute the reader transcribes."""

TYPE_POSTURES: dict[str, tuple[str, ...]] = {
    "tongue": ("standing on its edge", "standing on edge", "that stands on its edge", "standing upright",
               "on its edge", "standing up on its edge", "upright on its edge", "standing on its thin side"),
    "bar": ("lying flat", "lying down", "flat on the table", "lying on its side", "lying long-ways",
            "lying flat on the table", "that lies flat", "laid flat"),
    "peg": ("standing on end", "sticking up", "pointing up", "standing tall", "poking up", "standing straight up",
            "that sticks up", "standing on its end"),
}
"""How a block of a type sits ("the thin slab standing on its edge" is a tongue): with a noun
that names no type, the posture names it."""

NEAR_WORDS: tuple[str, ...] = ("next to", "near", "by", "beside", "close to", "just below", "just above",
                               "right under", "above", "below", "underneath", "between")
"""Words that place a block by another one without a side the reader transcribes ("the pin next
to the green cube", "the cube just below the red bar")."""

RELATIVE_PLACES: tuple[str, ...] = ("just above it", "right below it", "to its right", "to the left of it",
                                    "below and to its left", "above it on the left", "next to it", "just under it",
                                    "that is above it", "right above it", "up and to the right of it", "beside it",
                                    "below it", "to its upper left", "a bit to its right", "just left of it")
"""Where a block is from the block named before it ("the purple box right above it"): no
attribute the reader transcribes, and no action."""

EXCLUSIONS: tuple[str, ...] = (". {X} is not involved", ". leave {X} where it is", ", not {X}", ", rather than {X}",
                               ". do not confuse it with {X}", ", keeping it clear of {X}", "; ignore {X}",
                               "; {X} stays where it is", ". don't touch {X}", ". do not use {X}",
                               ", leaving {X} alone", " (not {X})", ". {X} is not the one", "; {X} stays put",
                               ", and not {X}", ". careful with {X}")
"""Remarks about a block that takes no part ({X}): words outside any reference."""

APPOSITIVES: tuple[str, ...] = (", the one {PL}", ", the {S} one", ", the {S} one {PL}", ", that {S} thing",
                                " - the one {PL}", ", the one that's {PL}", ", the {S} one {PO}", " (the one {PL})",
                                ", the one {PO}", ", the {S} one, {PL}", " (the {S} one {PL})", ", i mean the one {PL}")
"""A second description after a reference, of the same block ({S}: a shape word; {PL}: a place;
{PO}: a posture): part of the reference."""

PLACES: dict[str, tuple[str, ...]] = {
    "left": ("on the left", "to the left", "on the left side", "over on the left", "at the left",
             "on the left of the picture", "furthest to the left", "on the far left",
               "near the left edge", "at the left edge of the table", "in the left area", "on the left of the table"),
    "right": ("on the right", "to the right", "on the right side", "over on the right", "at the right",
              "on the right of the picture", "furthest to the right", "on the far right",
               "near the right edge", "at the right edge of the table", "in the right area", "on the right of the table"),
    "top": ("at the top", "at the top of the picture", "near the top", "up top", "at the top of the image",
            "higher up in the picture", "up at the top", "near the top edge",
               "at the top of the table", "up near the top", "in the top area", "higher up"),
    "bottom": ("at the bottom", "at the bottom of the picture", "near the bottom", "down at the bottom",
               "at the bottom of the image", "lower down in the picture", "down below", "near the bottom edge",
               "at the bottom of the table", "down by the bottom edge", "in the bottom area", "lower down"),
    "top left": ("in the top left", "in the top left corner", "at the top left", "in the upper left",
                 "up in the top left", "top left", "in the upper left corner", "at the upper left",
               "in the top left area", "in the upper left corner area", "near the top left", "up at the upper left"),
    "top right": ("in the top right", "in the top right corner", "at the top right", "in the upper right",
                  "up in the top right", "top right", "in the upper right corner", "at the upper right",
               "in the top right area", "in the upper right corner area", "near the top right", "up at the upper right"),
    "bottom left": ("in the bottom left", "in the bottom left corner", "at the bottom left", "in the lower left",
                    "down in the bottom left", "bottom left", "in the lower left corner", "at the lower left",
               "in the bottom left area", "in the lower left corner area", "near the bottom left", "down at the lower left"),
    "bottom right": ("in the bottom right", "in the bottom right corner", "at the bottom right", "in the lower right",
                     "down in the bottom right", "bottom right", "in the lower right corner", "at the lower right",
               "in the bottom right area", "in the lower right corner area", "near the bottom right", "down at the lower right"),
    "middle": ("in the middle", "in the centre", "in the center", "in the middle of the picture",
               "at the centre of the image", "right in the middle", "near the middle", "in the center of the picture",
               "in the middle of the table", "in the centre of the table", "near the centre", "in the central area"),
}
"""Where in the picture a block is, per place (as the image shows it: left / right, top / bottom)."""

PLACE_ADJECTIVES: dict[str, tuple[str, ...]] = {
    "left": ("left", "leftmost", "left-hand", "far-left"),
    "right": ("right", "rightmost", "right-hand", "far-right"),
    "top": ("upper", "top", "topmost", "higher"),
    "bottom": ("lower", "bottom", "bottommost", "lowest"),
    "top left": ("top-left", "upper-left", "top left", "upper left"),
    "top right": ("top-right", "upper-right", "top right", "upper right"),
    "bottom left": ("bottom-left", "lower-left", "bottom left", "lower left"),
    "bottom right": ("bottom-right", "lower-right", "bottom right", "lower right"),
    "middle": ("middle", "central", "centre", "center"),
}
"""Places in the picture said as an adjective before the noun ("the left one", "the upper cube")."""

PREAMBLES: tuple[str, ...] = ("there are two {D}s.", "there's two {D}s,", "of the two {D}s,", "two {D}s here.",
                              "both of these are {C},", "careful, there are two {D}s:", "we have two {D}s;",
                              "i see two {D}s.", "there are a couple of {D}s,", "two of them are {C}.",
                              "heads up, two {D}s.", "mind, two {D}s here,")
"""A remark before the request that there are look-alikes ({D}: colour and noun; {C}: a colour)."""

UNPLACED: tuple[str, ...] = ("over there", "by itself", "on the table", "nearest the edge", "closest to you",
                             "near the camera", "all alone", "that you can see")
"""Words after a reference that say no place in the picture."""

RELATION_WORDS: dict[str, tuple[str, ...]] = {
    "left": ("left of", "to the left of", "on the left of", "on the left side of", "just left of",
             "to the left side of", "left of where", "directly left of"),
    "right": ("right of", "to the right of", "on the right of", "on the right side of", "just right of",
              "to the right side of", "right of where", "directly right of"),
    "front": ("in front of", "closer to the camera than", "before", "nearer than", "ahead of",
              "in front of where", "just in front of", "nearer to you than"),
    "behind": ("behind", "at the back of", "beyond", "in back of", "farther away than", "past",
               "further back than", "just behind"),
}
"""Spatial relations inside a reference ("the cube left of the bar"), per relation kind."""

# --- actions --------------------------------------------------------------------------------------

VERBS: dict[str, tuple[str, ...]] = {
    "into": ("insert", "put", "push", "plug", "stick", "drop", "lower", "slide", "slot", "fit", "poke",
             "place", "shove", "set", "sink", "feed", "seat", "jam", "pop", "get", "stuff", "guide",
             "press", "thread"),
    "join": ("combine", "join", "mate", "connect", "couple", "attach", "fit", "lock", "engage",
             "put together", "assemble", "marry", "interlock", "match up", "hook up", "link"),
    "stack": ("stack", "put", "place", "set", "rest", "pile", "lay", "sit", "drop", "balance", "lower",
              "stand", "mount", "perch", "lift", "move"),
    "side": ("put", "place", "set", "move", "position", "assemble", "attach", "leave", "drop", "stand",
             "park", "line up", "slide", "bring", "shift", "mount"),
}
"""Verbs per family: ``into`` (insert or combine, by the base), ``join`` (combine or insert),
``stack`` and ``side`` (front, right, left, back)."""

PREPS: dict[str, tuple[str, ...]] = {
    "insert": ("into", "in", "inside", "down into", "into the hole of", "in the hole of", "into the hole in",
               "into the opening of", "inside of", "all the way into", "through the top of", "deep into",
               "into the round hole of", "into the hole on top of", "in the hole in", "down the hole of",
               "into the hole on", "in the hole on", "down into the hole of", "right into the hole of"),
    "combine": ("into", "in", "into the slot of", "with", "into the groove of", "in the channel of",
                "into the channel of", "in the slot of", "onto", "to", "into the notch of", "inside",
                "into the groove in", "along the slot of", "into the slot in", "down the channel of",
                "into the groove on", "into the slot on", "in the groove on", "along the groove of"),
    "join": ("with", "to", "and", "onto", "together with", "to fit", "into", "against"),
    "stack": ("on", "onto", "on top of", "upon", "atop", "on to", "over", "up on", "on the top of",
              "right on top of", "on the top face of", "down on top of", "stacked on", "on the upper face of",
              "up onto", "squarely on"),
    "front": ("in front of", "to the front of", "at the front of", "on the front side of", "before",
              "ahead of", "on the near side of", "in front, next to", "just in front of",
              "against the front of", "by the front of", "at the near side of",
              # in the picture: its top is the front
              "above", "just above", "right above", "directly above", "up above", "straight above",
              "higher up than", "up from", "above and next to", "on the upper side of", "on the top side of",
              "just up from"),
    "back": ("behind", "to the back of", "at the back of", "in back of", "at the rear of",
             "on the far side of", "beyond", "against the back of", "on the back side of",
             "just behind", "to the rear of", "past",
             # in the picture: its bottom is the back
             "below", "just below", "right below", "directly below", "under", "underneath",
             "beneath", "right under", "lower down than", "down from", "on the lower side of",
             "on the bottom side of", "just under", "straight below", "directly under", "down below"),
    "left": ("to the left of", "on the left of", "left of", "on the left side of", "to the left side of",
             "at the left of", "against the left side of", "by the left side of", "just left of",
             "next to, on the left of", "on the left-hand side of", "along the left of",
              "left from", "to the left from", "on the left hand of", "at the left hand of"),
    "right": ("to the right of", "on the right of", "right of", "on the right side of", "to the right side of",
              "at the right of", "against the right side of", "by the right side of", "just right of",
              "next to, on the right of", "on the right-hand side of", "along the right of",
              "right from", "to the right from", "on the right hand of", "at the right hand of"),
}
"""Prepositions per action (``join``: those that go with the joining verbs)."""

BESIDE: tuple[str, ...] = ("next to", "beside", "by", "alongside", "up against", "near", "right next to",
                         "besides", "against", "close to", "flush with", "right beside", "snug against")
"""Prepositions that say beside but not which side: a side complement says it ("next to the bar,
on its left")."""

SIDE_COMPLEMENTS: dict[str, tuple[str, ...]] = {
    "front": ("on its top side in the picture", "on the side towards the top of the picture", "towards the top of the image",
              "on the upper side", "on the top-of-picture side", "on the side facing the top of the picture",
              "toward the top of the pic", "(top side of it in the picture)", "on the side nearer the top",
              "up towards the top of the frame", "on its upper side in the image", "(towards the top of the screen)",
              "toward the camera", "on the camera side", "on the side facing the robot", "on the far side, toward the robot",
              "nearer the robot", "so it ends up above it in the picture", "(in front = the upper side, nearer the camera)",
              "i mean on its top side in the picture", "on the side of it toward the robot", "just above it in the view",
              "up toward the top edge", "so above it, toward the camera", "top side of {N} as seen here",
              "on the upper side of {N} in the picture", "above {N} in the view"),
    "back": ("on its bottom side in the picture", "on the side towards the bottom of the picture",
             "towards the bottom of the image", "on the lower side", "on the bottom-of-picture side",
             "on the side facing the bottom of the picture", "toward the bottom of the pic",
             "(bottom side of it in the picture)", "on the side nearer the bottom", "down towards the bottom of the frame",
             "on its lower side in the image", "(towards the bottom of the screen)",
             "away from the camera", "on the side away from the robot", "lower in the image", "so below it in the image",
             "closer to the bottom of the frame", "on the side of it away from the robot", "toward the bottom edge",
             "so it ends up below it in the picture", "(behind = the lower side, further from the camera)",
             "i mean on its bottom side in the picture", "just under it in the view", "down toward the bottom edge",
             "bottom side of {N} as seen here", "on the lower side of {N} in the picture", "below {N} in the view"),
    "left": ("on its left", "on its left side", "on the left-hand side", "to its left", "on the left side of it",
             "left side", "on {N}'s left", "on {N}'s left side", "to {N}'s left", "on {N}'s left-hand side",
             "on the left of it", "(left side as seen)", "left side of {N} as seen here", "on the left of {N} in the picture"),
    "right": ("on its right", "on its right side", "on the right-hand side", "to its right", "on the right side of it",
              "right side", "on {N}'s right", "on {N}'s right side", "to {N}'s right", "on {N}'s right-hand side",
              "on the right of it", "(right side as seen)", "right side of {N} as seen here",
              "on the right of {N} in the picture"),
}
"""Phrases after the base that say which side of it ({N}: the base's noun, "on the box's right");
for front and back, as the picture shows them."""

CLARIFY: tuple[str, ...] = ("(not the {C} one)", ", not the {C} one", "- not the {C} one", "(the {C} one is another)",
                            ", not the other one", "(not the one {PL})", ", not this one", "— the plain one",
                            ", i mean the {C} one, no wait, this one", "(careful, not the {C} one)",
                            ", not that one {PL}", "(the other {C} one stays)")
"""Asides after a reference that only say which block it is not ({C}: another colour; {PL}: a place)."""

PURPOSES: tuple[str, ...] = ("so we can test the fit,", "for the next test,", "to clear some space,",
                             "so that they line up,", "for the demo,", "to free up the corner,", "as a check,",
                             "so the pieces sit together,", "before lunch,", "for the photo,",
                             "to make room,", "while you're at it,")
"""Reasons said before the request."""

PICKUP: tuple[str, ...] = ("pick up", "grab", "take", "get", "lift", "fetch", "hold", "grasp", "collect",
                           "seize", "pick", "snatch")
"""Verbs of a first step that takes the target ("grab X and ...")."""

# --- the sentence around it -------------------------------------------------------------------------

OPENERS: tuple[str, ...] = ("please", "could you", "can you", "would you", "i'd like you to", "i need you to",
                            "go ahead and", "now", "next,", "ok robot,", "hey,", "robot, please",
                            "alright,", "so", "um,", "okay so", "right, now", "time to", "let's",
                            "would you please", "i want you to", "kindly", "could you please", "uh")
"""Words before the command."""

CLOSERS: tuple[str, ...] = ("please", "thanks", "for me", "if you can", "thank you", "cheers", "now",
                            "when you're ready", "carefully", "gently", "right away", "ok?")
"""Words after the command."""

SHORTHAND: dict[str, str] = {"block": "blk", "with": "w/", "cylinder": "cyl", "please": "pls", "thanks": "thx",
                             "green": "grn", "yellow": "yel", "purple": "purp", "orange": "org", "bottom": "btm",
                             "right": "rt", "left": "lft"}
"""Words a terse writer shortens ("the red blk w/ the hole", "grn cyl")."""

FILLERS: tuple[str, ...] = ("um", "uh", "like", "er", "you know", "hmm", "so", "well")
"""Spoken fillers that can appear between words."""

DESTINATIONS: tuple[str, ...] = ("the table", "the floor", "the bin", "the shelf", "the tray", "my hand",
                                 "the corner", "the edge of the table", "your pocket", "the bucket",
                                 "the drawer", "the window")
"""Places that are no block: "put the cube on the floor" is no assembly."""

UNSUPPORTED: tuple[str, ...] = (
    "throw {T}", "paint {T} blue", "break {T}", "roll {T} away", "spin {T}", "flip {T} over", "shake {T}",
    "clean {T}", "hide {T}", "hand me {T}", "give me {T}", "bring me {T}", "count the blocks", "weigh {T}",
    "measure {T}", "pick up {T}", "knock over {T}", "remove {T}", "take {T} away", "throw {T} at {B}",
    "hit {B} with {T}", "swap {T} and {B}", "sort the blocks by colour", "line up all the blocks",
    "toss {T} to me", "crush {T}", "kick {T}", "wave {T} around", "rotate {T}", "turn {T} upside down",
    "lick {T}", "eat {T}", "melt {T}", "smash {B} with {T}", "push {T} off the table", "juggle the blocks",
    "bury {T}", "wrap {T}", "colour {T} red", "point at {T}",
)
"""Requests the cell cannot carry out ({T}, {B}: block references)."""

QUESTIONS: tuple[str, ...] = (
    "is {T} {R} {B}?", "where is {T}?", "what colour is {T}?", "how many blocks are there?", "can you see {T}?",
    "which block is the biggest?", "is there {T} on the table?", "what is {T} made of?",
    "did you put {T} on {B}?", "how tall is {T}?", "why is {T} there?", "is {T} bigger than {B}?",
    "what shape is {T}?", "are there any red blocks?", "does {B} have a hole?", "is {T} touching {B}?",
    "who moved {T}?", "how far is {T} from {B}?", "what are you doing?", "are you ready?",
)
"""Questions and remarks about the scene: no request."""

CHATTER: tuple[str, ...] = (
    "hello", "good morning", "thank you", "never mind", "stop", "ok", "the weather is nice today",
    "i like pizza", "what time is it", "this is a test", "nice work", "hmm let me think", "wait",
    "sorry, wrong window", "testing one two three", "the quick brown fox jumps over the lazy dog",
    "my cat is asleep", "how are you", "lunch is at noon", "see you tomorrow",
)
"""Things said that are no instruction."""

WORDS: tuple[str, ...] = (
    "apple", "river", "seven", "blue", "quickly", "under", "bottle", "music", "window", "the", "of", "and",
    "green", "purple", "cloud", "table", "run", "jump", "into", "on", "cube", "block", "paper", "yesterday",
    "phone", "happy", "garden", "orange", "slowly", "mountain", "please", "put", "red", "stone", "bridge",
)
"""Words for word salads (nonsense that contains block and colour words)."""
