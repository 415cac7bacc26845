"""scripts/speak_to_avatar.py's latency figure rests on finding which stream sample an utterance became from the
frames' audio levels: levels computed by the streaming generator's own rule at a known offset are aligned back to
that offset, and a frame's latency is counted from the chunk that completed its audio."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import soundfile as sf

from gesturecast.model.features.silence import audio_levels

SCRIPTS = Path(__file__).resolve().parents[2] / "scripts"
sys.path.insert(0, str(SCRIPTS))  # the scripts are not a package

import speak_to_avatar  # noqa: E402


def test_the_levels_give_back_the_offset_and_the_chunk(data_dir: Path) -> None:
    speech = sf.read(data_dir / "speech/arctic_a0007.wav", dtype="float32")[0][:16000]
    offset = 12345  # the stream sample the utterance's first sample became (silence before and after)
    stream = np.concatenate([np.zeros(offset, dtype=np.float32), speech, np.zeros(8000, dtype=np.float32)])
    ends = speak_to_avatar.frame_ends(len(stream) * 30 // 16000)
    window = np.zeros(800, dtype=np.float32)
    levels = dict(enumerate(audio_levels(window, stream, ends + 800).tolist()))
    assert speak_to_avatar.align(levels, ends, speech.astype(np.float64)) == offset

    chunk, sent = 320, 1000.0
    times = [sent + k * 0.02 for k in range((len(speech) + chunk - 1) // chunk)]
    received = {k: (times[-1] + 0.1, level) for k, level in levels.items()}
    latencies = speak_to_avatar._latencies(received, [times], speech.astype(np.float64), 16000, chunk, 0.5)
    needed = ends - offset
    inside = (needed > 0) & (needed <= len(speech))
    assert len(latencies) == inside.sum()
    expected = [(times[-1] + 0.1 - times[min(len(times) - 1, (int(n) - 1) // chunk)]) * 1000 for n in needed[inside]]
    np.testing.assert_allclose(np.sort(latencies), np.sort(expected))
