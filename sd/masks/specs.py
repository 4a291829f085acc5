"""Mask-model spec strings (`segformer-5`, `persam-1`, `corrupt-drop0.2+erode1`): their
grammar and parser, with no dependency on the sources themselves, so that the sources
(sd.masks.base, sd.masks.corrupted), the analysis and the CLI all parse them one way."""
from __future__ import annotations

import re
from dataclasses import dataclass

from sd.errors import UserError

KINDS = ("segformer", "persam", "corrupt")
FITTED_KINDS = ("segformer", "persam")
SPEC_FORMS = ("segformer-N", "persam-1", "corrupt-drop0.3", "corrupt-erode1",
               "corrupt-dilate2", "corrupt-flicker0.2", "corrupt-drop0.2+erode1")


@dataclass(frozen=True)
class MaskSpec:
    """A parsed spec string."""
    text: str                       # the spec as written, e.g. "segformer-5"
    kind: str                       # segformer | persam | corrupt
    n_examples: int | None = None   # segformer-N / persam-1: examples the model is fitted on
    corruptions: tuple = ()         # corrupt-*: ((op, value), ...) in the order written


def parse_spec(text: str) -> MaskSpec:
    """`segformer-5` / `persam-1` / `corrupt-drop0.2+erode1` -> MaskSpec; UserError otherwise."""
    text = str(text).strip()
    kind, _, rest = text.partition("-")
    if kind not in KINDS:
        raise UserError(f"unknown mask model {text!r}; valid forms: {', '.join(SPEC_FORMS)}")
    if kind == "corrupt":
        return MaskSpec(text=text, kind=kind, corruptions=parse_corruptions(rest, text))
    if not re.fullmatch(r"[1-9][0-9]*", rest):
        raise UserError(f"mask model {text!r}: expected {kind}-N with N the number of "
                        f"examples (a positive integer), e.g. {kind}-{1 if kind == 'persam' else 5}")
    n = int(rest)
    if kind == "persam" and n != 1:
        raise UserError(f"mask model {text!r}: PerSAM is one-shot; the only valid form is persam-1")
    return MaskSpec(text=text, kind=kind, n_examples=n)


PROBABILITY_OPS = ("drop", "flicker")
RADIUS_OPS = ("erode", "dilate")
OPS = PROBABILITY_OPS + RADIUS_OPS
MAX_PARTS = 256                  # parts is uint8, so ids are < 256


def parse_corruptions(text: str, spec: str) -> tuple:
    """'drop0.2+erode1' -> (('drop', 0.2), ('erode', 1))."""
    if not text:
        raise UserError(f"mask model {spec!r}: expected corrupt-OP with OP one of "
                        f"{', '.join(o + ('P' if o in PROBABILITY_OPS else 'K') for o in OPS)}")
    ops = []
    for item in text.split("+"):
        match = re.fullmatch(r"([a-z]+)([0-9]*\.?[0-9]+)", item)
        op = match.group(1) if match else item
        if not match or op not in OPS:
            raise UserError(f"mask model {spec!r}: unknown corruption {item!r}; valid: "
                            "drop<P>, flicker<P> (0 <= P <= 1), erode<K>, dilate<K> (K >= 1 pixels)")
        value = float(match.group(2))
        if op in PROBABILITY_OPS and not 0.0 <= value <= 1.0:
            raise UserError(f"mask model {spec!r}: {op} probability {value} is not in [0, 1]")
        if op in RADIUS_OPS:
            if value != int(value) or value < 1:
                raise UserError(f"mask model {spec!r}: {op} radius {match.group(2)!r} must be an integer >= 1")
            value = int(value)
        ops.append((op, value))
    return tuple(ops)
