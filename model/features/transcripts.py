"""Word timings (Praat TextGrid, TSV, JSON) and an energy voice-activity detector, turned into the
speech segments that data preparation keeps (silences longer than a threshold are cut)."""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gesturecast.model.core.errors import InputFileError


@dataclass(frozen=True)
class Word:
    """One spoken word and its interval in seconds."""

    start: float
    end: float
    text: str


_INTERVAL = re.compile(r'xmin\s*=\s*([-+0-9.eE]+)\s*xmax\s*=\s*([-+0-9.eE]+)\s*text\s*=\s*"((?:[^"]|"")*)"', re.S)


def read_textgrid(path: str | Path, tier: str = "words") -> list[Word]:
    """Words of one interval tier of a Praat TextGrid (long text format); empty intervals are silence."""
    path = Path(path)
    text = _read_text(path)
    if "ooTextFile" not in text or "IntervalTier" not in text:
        raise InputFileError(path, "not a Praat TextGrid (no ooTextFile header or IntervalTier)")
    tiers = re.split(r"item\s*\[\d+\]\s*:", text)[1:]
    for block in tiers:
        name = re.search(r'name\s*=\s*"([^"]*)"', block)
        if name and name.group(1) == tier:
            body = block.split("intervals:", 1)[-1]
            words = [Word(float(a), float(b), t.replace('""', '"').strip()) for a, b, t in _INTERVAL.findall(body)]
            return [w for w in words if w.text]
    raise InputFileError(path, f"no interval tier named {tier!r}")


def read_tsv(path: str | Path) -> list[Word]:
    """Words from a GENEA-style TSV: `start<TAB>end<TAB>word` per line (a header line is allowed)."""
    path = Path(path)
    words = []
    for number, line in enumerate(_read_text(path).splitlines(), start=1):
        fields = line.strip().split("\t")
        if not line.strip():
            continue
        if len(fields) < 3:
            raise InputFileError(path, "expected start, end and word separated by tabs", line=number)
        try:
            start, end = float(fields[0]), float(fields[1])
        except ValueError:
            if number == 1:
                continue
            raise InputFileError(path, "start and end must be numbers (seconds)", line=number) from None
        words.append(Word(start, end, fields[2].strip()))
    return [w for w in words if w.text]


def read_json(path: str | Path) -> list[Word]:
    """Words from JSON: a list of {"start", "end", "word"|"text"} objects, or {"words": [...]}."""
    path = Path(path)
    try:
        data = json.loads(_read_text(path))
    except json.JSONDecodeError as exc:
        raise InputFileError(path, f"invalid JSON: {exc.msg}", line=exc.lineno) from None
    items = data.get("words", []) if isinstance(data, dict) else data
    try:
        words = [Word(float(w["start"]), float(w["end"]), str(w.get("word", w.get("text", "")))) for w in items]
    except (KeyError, TypeError, ValueError):
        raise InputFileError(path, 'each word needs numeric "start" and "end" and a "word" or "text"') from None
    return [w for w in words if w.text]


def read_words(path: str | Path) -> list[Word]:
    """Read word timings, choosing the reader by the file's suffix (.TextGrid, .tsv, .json)."""
    suffix = Path(path).suffix.lower()
    readers = {".textgrid": read_textgrid, ".tsv": read_tsv, ".json": read_json}
    if suffix not in readers:
        raise InputFileError(path, "word timings must be .TextGrid, .tsv or .json")
    return readers[suffix](path)


def speech_segments_from_words(
    words: list[Word], duration: float, max_silence: float = 0.5, margin: float = 0.1
) -> list[tuple[float, float]]:
    """Intervals to keep: words merged across gaps up to `max_silence`, padded by `margin`, within the take."""
    intervals = sorted((max(0.0, w.start - margin), min(duration, w.end + margin)) for w in words if w.end > w.start)
    return _merge(intervals, max_silence - 2 * margin)


def speech_segments_from_energy(
    x: np.ndarray, sr: int, max_silence: float = 0.5, margin: float = 0.1, threshold_db: float = -35.0
) -> list[tuple[float, float]]:
    """Intervals to keep when there is no transcript: 25 ms frames louder than `threshold_db` below the
    take's loud level (95th percentile of frame energy) count as voiced; gaps over `max_silence` are cut."""
    hop = int(0.01 * sr)
    win = int(0.025 * sr)
    if len(x) < win:
        return []
    frames = np.lib.stride_tricks.sliding_window_view(x, win)[::hop]
    energy_db = 10 * np.log10(np.mean(frames.astype(np.float64) ** 2, axis=1) + 1e-12)
    voiced = energy_db > np.percentile(energy_db, 95) + threshold_db
    starts = (np.flatnonzero(voiced) * hop / sr).tolist()
    duration = len(x) / sr
    intervals = [(max(0.0, t - margin), min(duration, t + win / sr + margin)) for t in starts]
    return _merge(intervals, max_silence - 2 * margin)


def _merge(intervals: list[tuple[float, float]], max_gap: float) -> list[tuple[float, float]]:
    """Merge sorted intervals whose gaps are at most `max_gap` seconds."""
    merged: list[tuple[float, float]] = []
    for start, end in intervals:
        if merged and start - merged[-1][1] <= max_gap:
            merged[-1] = (merged[-1][0], max(merged[-1][1], end))
        else:
            merged.append((start, end))
    return merged


def _read_text(path: Path) -> str:
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise InputFileError(path, f"cannot read: {exc.strerror}") from None
    for encoding in ("utf-8-sig", "utf-16"):
        try:
            return raw.decode(encoding)
        except UnicodeDecodeError:
            continue
    raise InputFileError(path, "not a text file (neither UTF-8 nor UTF-16)")
