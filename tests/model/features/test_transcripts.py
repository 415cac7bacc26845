"""Word-timing readers and the speech segments that data preparation keeps."""

from __future__ import annotations

import numpy as np
import pytest
import soundfile as sf

from gesturecast.model.core.errors import InputFileError
from gesturecast.model.features.transcripts import (
    Word,
    read_json,
    read_textgrid,
    read_tsv,
    read_words,
    speech_segments_from_energy,
    speech_segments_from_words,
)
from helpers.data import read_phone_label, room_tone


def test_zeggs_textgrid(zeggs_dir):
    words = read_textgrid(zeggs_dir / "001_Neutral_0_x_1_0.TextGrid")
    assert words[0] == Word(5.98, 6.06, "i")
    assert words[1].text == "think"
    assert all(w.text for w in words)
    assert all(a.end <= b.start + 1e-9 for a, b in zip(words, words[1:]))
    assert words[-1].end <= 121.434


def test_segments_cut_long_silences_only():
    words = [Word(1.0, 1.5, "a"), Word(1.8, 2.0, "b"), Word(3.0, 3.5, "c")]
    segments = speech_segments_from_words(words, duration=4.0, max_silence=0.5, margin=0.1)
    np.testing.assert_allclose(segments, [(0.9, 2.1), (2.9, 3.6)])


def test_energy_vad_finds_tone_bursts():
    sr = 16000
    t = np.arange(sr * 4) / sr
    x = np.zeros_like(t)
    for start, end in [(0.5, 1.2), (1.5, 2.0), (3.0, 3.6)]:  # the 0.3 s gap is kept, the 1 s gap is cut
        on = (t >= start) & (t < end)
        x[on] = 0.3 * np.sin(2 * np.pi * 220 * t[on])
    x += 1e-4 * np.random.default_rng(0).standard_normal(len(x))
    segments = speech_segments_from_energy(x, sr, max_silence=0.5, margin=0.1)
    assert len(segments) == 2
    assert segments[0][0] == pytest.approx(0.4, abs=0.03) and segments[0][1] == pytest.approx(2.1, abs=0.04)
    assert segments[1][0] == pytest.approx(2.9, abs=0.03) and segments[1][1] == pytest.approx(3.7, abs=0.04)


def test_energy_vad_on_real_speech_agrees_with_transcript(data_dir):
    """ARCTIC a0009 six times with 0.8 s of its own room tone between: its HTS phone alignment times the speech."""
    sentence, sr = sf.read(data_dir / "speech/arctic_a0009.wav")
    phones = read_phone_label(data_dir / "speech/arctic_a0009_phone.lab")
    period = (len(sentence) + len(room_tone(0.8))) / sr
    x = np.concatenate([np.concatenate([sentence, room_tone(0.8)]) for _ in range(6)])
    words = [Word(p.start + k * period, p.end + k * period, p.text) for k in range(6) for p in phones]
    by_words = speech_segments_from_words(words, len(x) / sr)
    by_energy = speech_segments_from_energy(x, sr)
    grid = np.arange(0, len(x) / sr, 0.01)

    def inside(segments: list[tuple[float, float]]) -> np.ndarray:
        return np.any([(grid >= a) & (grid < b) for a, b in segments], axis=0)

    agreement = np.mean(inside(by_words) == inside(by_energy))
    assert agreement > 0.85


def test_tsv_and_json(tmp_path):
    tsv = tmp_path / "a.tsv"
    tsv.write_text("start\tend\tword\n0.5\t0.9\thello\n1.0\t1.4\tworld\n")
    assert [w.text for w in read_words(tsv)] == ["hello", "world"]
    js = tmp_path / "a.json"
    js.write_text('{"words": [{"start": 0.1, "end": 0.3, "word": "hi"}]}')
    assert read_json(js) == [Word(0.1, 0.3, "hi")]


@pytest.mark.parametrize(
    "name, content, reader",
    [
        ("bad.tsv", "0.5\t0.9\thello\nabc\t1\tx\n", read_tsv),
        ("bad.tsv", "0.5 0.9 hello\n", read_tsv),
        ("bad.json", "{not json", read_json),
        ("bad.json", '[{"start": "x"}]', read_json),
        ("bad.TextGrid", "hello", read_textgrid),
        ("bad.txt", "", read_words),
    ],
)
def test_bad_files_name_the_file(tmp_path, name, content, reader):
    path = tmp_path / name
    path.write_text(content)
    with pytest.raises(InputFileError, match=name):
        reader(path)
