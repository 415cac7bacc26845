"""The face's channels, the vocabulary of VRM expressions: the order of the values every frame carries, their
VRM 1.0 names (raw OSC, WebSocket, recordings) and the VRM 0.x blend shape preset names VMC receivers match."""

from __future__ import annotations

#: Every face channel in frame order: the five vowels, the blink, the four gaze directions (all VRM 1.0 expression
#: names), then the overall mouth opening (not a VRM preset). Each value is in [0, 1].
FACE_NAMES: tuple[str, ...] = (
    "aa",
    "ih",
    "ou",
    "ee",
    "oh",
    "blink",
    "lookUp",
    "lookDown",
    "lookLeft",
    "lookRight",
    "mouthOpen",
)
VOWELS: tuple[str, ...] = FACE_NAMES[:5]
#: Index of each channel in FACE_NAMES.
FACE_INDEX: dict[str, int] = {name: index for index, name in enumerate(FACE_NAMES)}
#: The VRM 0.x blend shape preset of each VRM 1.0 expression (what VSeeFace, Warudo and EVMC4U match by name).
VRM0_NAMES: dict[str, str] = {
    "aa": "A",
    "ih": "I",
    "ou": "U",
    "ee": "E",
    "oh": "O",
    "blink": "Blink",
    "lookUp": "LookUp",
    "lookDown": "LookDown",
    "lookLeft": "LookLeft",
    "lookRight": "LookRight",
}
