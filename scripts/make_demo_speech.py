"""Writes the demo's bundled speech (model/assets/demo_speech.wav): 20 s of espeak-ng speech from the
procedural corpus's grammar, with pauses, 16 kHz mono 16-bit.

    python scripts/make_demo_speech.py [OUT.wav]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import soundfile as sf

from gesturecast.model.synth.speech import VoiceParams, synthesize_speech

OUT = Path(__file__).resolve().parents[1] / "model" / "assets" / "demo_speech.wav"


def main() -> None:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else OUT
    speech = synthesize_speech(np.random.default_rng(2026), 20.0, VoiceParams("en-us", 160, 50, 60))
    sf.write(out, speech.audio, speech.sample_rate, subtype="PCM_16")
    print(f"wrote {out}: {len(speech.audio) / speech.sample_rate:.1f} s, {len(speech.words)} words")


if __name__ == "__main__":
    main()
