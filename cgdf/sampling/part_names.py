"""A target region by name: a prompt (``legs``, ``"the chair's legs"``, ``backrest``) matched to
one of an object's part names without a language model. A prompt that spells a part's name
(``_``, ``-`` and spaces alike: ``part 3`` for ``part_3``, ``Leg.001``) names it; otherwise it
is normalised (case, ``_`` and ``-``, possessives, plurals, filler and object words dropped), then
matched exactly, then through a small synonym table, then by string similarity; a prompt that
matches none or several parts is an error that lists the object's parts. A text-to-segment model
(PartSLIP-style) would hand its regions over as point indices instead (a region file's
``indices``)."""

from __future__ import annotations

import difflib
import re

SYNONYMS = {
    "leg": ("foot", "feet", "support"), "back": ("backrest", "back rest", "rest"),
    "arm": ("armrest", "arm rest"), "seat": ("cushion", "sitting"),
    "top": ("tabletop", "table top", "surface", "desktop"), "handle": ("grip", "ear"),
    "rim": ("lip", "edge", "brim"), "base": ("stand", "bottom", "pedestal"),
    "shade": ("lampshade", "lamp shade"), "pole": ("rod", "stem", "post", "stalk"),
    "rung": ("step", "crossbar", "stretcher"), "rail": ("side", "upright", "stile"),
    "shelf": ("board", "tier"), "screen": ("display", "panel"), "head": ("headstock",),
    "body": ("bowl", "vessel", "container", "cup"), "neck": ("fretboard",),
    "handlebar": ("bar", "handlebars"), "saddle": ("seat",), "clamp": ("clip", "holder"),
    "ring": ("loop",), "lug": ("tab",),
}
"""Canonical (singular) part word → words that mean it. Matching tries a part's own name first,
so ``foot`` picks a monitor's ``foot`` before anything's legs."""

_FILLER = {"the", "a", "an", "of", "its", "on", "at", "part", "parts", "region", "area",
           "grasp", "grab", "hold"}
_OBJECTS = {"chair", "table", "stool", "bench", "shelf", "lamp", "guitar", "monitor", "vase",
            "mug", "bucket", "bike", "bicycle", "ladder", "stand", "object"}


LABELLED_INPUTS = ("procedural objects, dataset .h5 files, and OBJ/GLB/GLTF/PLY files that name "
                   "two or more parts (OBJ g/o groups, GLB/GLTF nodes, a PLY face label) carry "
                   "them")
"""Which inputs have part labels, for messages about one that has none."""


class PartNameError(ValueError):
    """A prompt that names none of an object's parts, or several."""


def match_part(prompt: str, part_names: tuple[str, ...] | list[str]) -> str:
    """The one part of ``part_names`` that ``prompt`` names."""
    parts = list(part_names)
    if not parts:
        raise PartNameError(f"region {prompt!r}: the object has no part labels "
                            f"({LABELLED_INPUTS}); use --regions or --region-file")
    named = [p for p in parts if _spelling(p) == _spelling(prompt)]
    if len(named) == 1:
        return named[0]
    words = normalise(prompt, drop_objects=True) or normalise(prompt)
    if not words:
        raise PartNameError(f"region {prompt!r}: names no part; the object has {parts}")
    for matcher in (_same, _synonym, _similar):
        found = [p for p in parts if matcher(words, normalise(p))]
        if len(found) == 1:
            return found[0]
        if len(found) > 1:
            raise PartNameError(f"region {prompt!r} could be any of {found}; the object has "
                                f"{parts}")
    raise PartNameError(f"region {prompt!r}: no such part; the object has {parts}")


def normalise(text: str, *, drop_objects: bool = False) -> tuple[str, ...]:
    """Lower-case singular words, without filler (and object names, when asked)."""
    text = re.sub(r"'s\b|s'\B", "", text.lower().replace("_", " ").replace("-", " "))
    words = [_singular(w) for w in re.findall(r"[a-z]+", text)]
    return tuple(w for w in words if w not in _FILLER
                 and not (drop_objects and w in _OBJECTS))


def meanings(phrase: str) -> set[str]:
    """The synonym table's head words that ``phrase`` can mean (``seat``: a seat or a
    saddle), or the phrase itself."""
    heads = {h for h, others in SYNONYMS.items() if phrase == h or phrase in others}
    return heads or {phrase}


def _spelling(name: str) -> str:
    """A name with each run of ``_``, ``-`` and spaces as one space. Names that differ only in
    digits (``part_0``, ``part_3``) are told apart this way: normalising drops digits."""
    return " ".join(re.split(r"[\s_-]+", name)).strip()


def _singular(word: str) -> str:
    for plural, single in (("shelves", "shelf"), ("feet", "foot"), ("ies", "y")):
        if word.endswith(plural) and len(word) >= len(plural) + (plural == "ies"):
            return word[: -len(plural)] + single
    if re.search(r"(ss|us|is)$", word):
        return word
    if word.endswith(("ches", "shes", "xes")):
        return word[:-2]
    return word[:-1] if word.endswith("s") and len(word) > 3 else word


def _same(words: tuple[str, ...], part: tuple[str, ...]) -> bool:
    return words == part


def _synonym(words: tuple[str, ...], part: tuple[str, ...]) -> bool:
    return bool(meanings(" ".join(words)) & meanings(" ".join(part)))


def _similar(words: tuple[str, ...], part: tuple[str, ...]) -> bool:
    a, b = " ".join(words), " ".join(part)
    return difflib.SequenceMatcher(None, a, b).ratio() >= 0.8
