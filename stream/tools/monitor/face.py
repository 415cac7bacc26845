"""The newest face values a stream carried (raw OSC /gesturecast/face, VMC /VMC/Ext/Blend/Val, WebSocket GCF2/GCF3
frames), kept by channel name and shown compactly on the monitor's status line."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from gesturecast.model.core.expressions import FACE_INDEX, FACE_NAMES, VOWELS, VRM0_NAMES
from gesturecast.stream.wire.osc_codec import OscMessage

_VRM1_OF = {vrm0: vrm1 for vrm1, vrm0 in VRM0_NAMES.items()}
_LOOKS = (("lookUp", "U"), ("lookDown", "D"), ("lookLeft", "L"), ("lookRight", "R"))


class FaceReading:
    """The latest value of each face channel (FACE_NAMES); `text` is "" until a face arrived."""

    def __init__(self) -> None:
        self.values = np.full(len(FACE_NAMES), math.nan)
        self.seen = False

    def set(self, name: str, value: float) -> None:
        """One channel by its VRM 1.0 or VRM 0.x name; unknown names and non-finite values are ignored."""
        index = FACE_INDEX.get(_VRM1_OF.get(name, name))
        if index is not None and math.isfinite(value):
            self.values[index] = min(max(float(value), 0.0), 1.0)
            self.seen = True

    def set_all(self, names: Sequence[str], values: Sequence[float]) -> None:
        """Channels named in order (a WebSocket hello's "face" and a frame's values)."""
        for name, value in zip(names, values):
            self.set(str(name), float(value))

    def read_osc(self, message: OscMessage) -> bool:
        """A /gesturecast/face message (`i f` then `s f` per channel); False when it is not well-formed."""
        tags = message.typetags
        if not (tags.startswith("if") and len(tags) % 2 == 0 and tags[2:] == "sf" * ((len(tags) - 2) // 2)):
            return False
        pairs = message.args[2:]
        self.set_all(pairs[0::2], pairs[1::2])
        return True

    def text(self) -> str:
        """E.g. "face open .42 aa .30 ih .00 ou .12 ee .00 oh .00 blink .00 look U.05 L.10" ("" before any face);
        channels not received are left out, a gaze direction only when it is not 0."""
        if not self.seen:
            return ""
        value = {name: self.values[index] for name, index in FACE_INDEX.items() if math.isfinite(self.values[index])}
        parts = [f"{label} {value[name]:.2f}".replace("0.", ".") for label, name in _SHOWN if name in value]
        looks = [f"{letter}{value[name]:.2f}".replace("0.", ".") for name, letter in _LOOKS if value.get(name, 0) > 0]
        return "face " + " ".join(parts + (["look " + " ".join(looks)] if looks else []))


_SHOWN = (("open", "mouthOpen"), *((vowel, vowel) for vowel in VOWELS), ("blink", "blink"))
