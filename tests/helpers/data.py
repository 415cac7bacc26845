"""The tests' recordings: the files shipped in tests/data, longer real speech built from them, and where the
ZEGGS take lives when a developer has it (its licence keeps it out of the repository)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import soundfile as sf

from gesturecast.model.features.transcripts import Word

DATA = Path(__file__).resolve().parents[1] / "data"
ARCTIC = (DATA / "speech" / "arctic_a0007.wav", DATA / "speech" / "arctic_a0009.wav")
ARCTIC_A0009_PHONES = DATA / "speech" / "arctic_a0009_phone.lab"
SR = 16000
ZEGGS_ABSENT = "ZEGGS test data absent: set GESTURECAST_TEST_DATA or place ../shared/data beside the checkout"
#: HTS labels of silence: the file's leading `sil` and any `pau` inside it.
_SILENT_PHONES = {"sil", "pau"}


def find_zeggs() -> Path | None:
    """The folder of the ZEGGS take: $GESTURECAST_TEST_DATA/zeggs, else ../shared/data/zeggs beside the checkout."""
    env = os.environ.get("GESTURECAST_TEST_DATA")
    roots = [Path(env)] if env else [DATA.parents[2] / "shared" / "data"]
    for root in roots:
        if (root / "zeggs" / "067_Speech_2_x_1_0.bvh").is_file():
            return root / "zeggs"
    return None


def read_phone_label(path: Path) -> list[Word]:
    """The spoken phones of an HTS full-context label file (times in 100 ns units), silences left out."""
    words = []
    for line in path.read_text().splitlines():
        start, end, label = line.split(maxsplit=2)
        phone = label.split("-", 1)[1].split("+", 1)[0]  # "a^b-PHONE+c=d@...": the centre phone
        if phone not in _SILENT_PHONES:
            words.append(Word(int(start) * 1e-7, int(end) * 1e-7, phone))
    return words


def room_tone(seconds: float) -> np.ndarray:
    """`seconds` of a0009's own leading silence (its recording's room noise), tiled: a pause a microphone hears."""
    silence = sf.read(ARCTIC[1], dtype="float32")[0][: int(read_phone_label(ARCTIC_A0009_PHONES)[0].start * SR)]
    return np.resize(silence, int(round(seconds * SR)))


def real_speech(seconds: float, pause: float = 0.8, lead: float = 0.0) -> np.ndarray:
    """`seconds` of real read speech at 16 kHz: the two ARCTIC sentences in turn, `pause` s of room tone between
    them, after `lead` s of digital silence (as a take starts); float32 in [-1, 1]."""
    clips = [sf.read(path, dtype="float32")[0] for path in ARCTIC]
    parts, total, i = [np.zeros(int(round(lead * SR)), np.float32)], int(round(lead * SR)), 0
    while total < seconds * SR:
        parts += [clips[i % 2], room_tone(pause)]
        total += len(parts[-2]) + len(parts[-1])
        i += 1
    return np.concatenate(parts)[: int(round(seconds * SR))]


def write_real_speech(path: Path, seconds: float, **options: float) -> Path:
    """Write `real_speech(seconds, **options)` as a 16 kHz 16-bit WAV at `path`; returns the path."""
    sf.write(path, real_speech(seconds, **options), SR, subtype="PCM_16")
    return path
