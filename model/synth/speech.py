"""Synthetic speech for the procedural corpus: espeak-ng through ctypes, a small sentence grammar, known pauses.

Each phrase is synthesised on its own; silences of chosen lengths are inserted between phrases, so pause
timings are exact. Word start times come from espeak's word events (sample positions); a word ends at the
next event, pulled back to the last voiced 10 ms frame before it. Audio is resampled 22050 → 16 kHz (soxr).
"""

from __future__ import annotations

import ctypes
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.features.audio_io import MODEL_SR, resample

#: Environment variable naming the espeak-ng shared library (default: the system's libespeak-ng.so.1).
LIBRARY_ENV = "GESTURECAST_ESPEAK_LIB"
DEFAULT_LIBRARY = "libespeak-ng.so.1"
MISSING_MESSAGE = "espeak-ng not found: apt-get install espeak-ng"
#: Voice + variant names the corpus draws from (all ship with espeak-ng's English data).
VOICES = (
    "en",
    "en-us",
    "en-gb-x-rp",
    "en-gb-scotland",
    "en+m1",
    "en+m3",
    "en+m4",
    "en+f1",
    "en+f2",
    "en+f4",
    "en-us+m2",
    "en-us+f3",
)

_AUDIO_OUTPUT_SYNCHRONOUS = 2
_INITIALIZE_DONT_EXIT = 0x8000
_POS_CHARACTER = 1
_CHARS_UTF8 = 1
_EVENT_TERMINATED, _EVENT_WORD, _EVENT_END, _EVENT_MSG_TERMINATED = 0, 1, 5, 6
_RATE, _VOLUME, _PITCH, _RANGE = 1, 2, 3, 4
_FRAME_S = 0.01
_SILENCE_DB = -40.0


class _Event(ctypes.Structure):
    """espeak_EVENT from speak_lib.h (the id union is 8 bytes: a pointer or char[8])."""

    _fields_ = [
        ("type", ctypes.c_int),
        ("unique_identifier", ctypes.c_uint),
        ("text_position", ctypes.c_int),
        ("length", ctypes.c_int),
        ("audio_position", ctypes.c_int),
        ("sample", ctypes.c_int),
        ("user_data", ctypes.c_void_p),
        ("id", ctypes.c_char * 8),
    ]


_CALLBACK = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_short), ctypes.c_int, ctypes.POINTER(_Event))


@dataclass(frozen=True)
class VoiceParams:
    """How a take is spoken: espeak voice name, rate (words/min), pitch and pitch range (0-100)."""

    voice: str
    rate: int
    pitch: int
    pitch_range: int


@dataclass(frozen=True)
class Word:
    """One spoken word and its interval in seconds."""

    start: float
    end: float
    word: str


@dataclass
class Speech:
    """A synthesised take: 16 kHz mono audio, word timings, phrase intervals with their text, and pauses."""

    audio: np.ndarray
    words: list[Word]
    phrases: list[tuple[float, float, str]]
    pauses: list[tuple[float, float]]
    sample_rate: int = MODEL_SR
    voice: VoiceParams | None = None

    @property
    def duration(self) -> float:
        """Length of the audio in seconds."""
        return len(self.audio) / self.sample_rate


@dataclass
class _Collector:
    """What the synthesis callback gathers for one phrase."""

    chunks: list[np.ndarray] = field(default_factory=list)
    events: list[tuple[int, int, int, int]] = field(default_factory=list)


class Espeak:
    """The espeak-ng library, initialised once per process for synchronous synthesis with events."""

    def __init__(self, library: str | None = None) -> None:
        path = library or os.environ.get(LIBRARY_ENV) or DEFAULT_LIBRARY
        try:
            self._lib = ctypes.CDLL(path)
        except OSError:
            raise GesturecastError(f"{MISSING_MESSAGE} (could not load {path})") from None
        lib = self._lib
        lib.espeak_Initialize.restype = ctypes.c_int
        lib.espeak_Initialize.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_char_p, ctypes.c_int]
        lib.espeak_SetVoiceByName.argtypes = [ctypes.c_char_p]
        lib.espeak_SetParameter.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int]
        lib.espeak_Synth.argtypes = [
            ctypes.c_char_p,
            ctypes.c_size_t,
            ctypes.c_uint,
            ctypes.c_int,
            ctypes.c_uint,
            ctypes.c_uint,
            ctypes.c_void_p,
            ctypes.c_void_p,
        ]
        self.sample_rate = int(lib.espeak_Initialize(_AUDIO_OUTPUT_SYNCHRONOUS, 0, None, _INITIALIZE_DONT_EXIT))
        if self.sample_rate <= 0:
            raise GesturecastError(f"{MISSING_MESSAGE} (espeak_Initialize failed: its voice data is missing)")
        self._collector = _Collector()
        self._callback = _CALLBACK(self._on_synth)
        lib.espeak_SetSynthCallback(self._callback)

    def _on_synth(self, wav: Any, count: int, events: Any) -> int:
        """Synthesis callback: keep the samples and the (type, text position, length, sample) of each event."""
        if count > 0:
            self._collector.chunks.append(np.ctypeslib.as_array(wav, (count,)).astype(np.float64) / 32768.0)
        i = 0
        # bounded: a corrupted engine state must never make this read (and keep) memory past the list's end
        while i < _MAX_EVENTS_PER_CALLBACK and events[i].type not in (_EVENT_TERMINATED, _EVENT_MSG_TERMINATED):
            e = events[i]
            self._collector.events.append((e.type, e.text_position, e.length, e.sample))
            i += 1
        return 0

    def set_voice(self, params: VoiceParams) -> None:
        """Select the voice and set rate, pitch and range (GesturecastError for an unknown voice)."""
        if self._lib.espeak_SetVoiceByName(params.voice.encode()) != 0:
            raise GesturecastError(f"espeak-ng has no voice {params.voice!r}")
        for parameter, value in (
            (_RATE, params.rate),
            (_PITCH, params.pitch),
            (_RANGE, params.pitch_range),
            (_VOLUME, 100),
        ):
            self._lib.espeak_SetParameter(parameter, int(value), 0)

    def synth(self, text: str) -> tuple[np.ndarray, list[tuple[int, int, int, int]]]:
        """Audio (float64 at `sample_rate`) and events (type, 1-based char position, length, sample) of text."""
        self._collector = _Collector()
        data = text.encode("utf-8")
        status = self._lib.espeak_Synth(data, len(data) + 1, 0, _POS_CHARACTER, 0, _CHARS_UTF8, None, None)
        if status != 0:
            raise GesturecastError(f"espeak-ng failed to synthesise {text!r} (error {status})")
        self._lib.espeak_Synchronize()
        audio = np.concatenate(self._collector.chunks) if self._collector.chunks else np.zeros(0)
        return audio, self._collector.events


_ENGINES: dict[str, Espeak] = {}


def espeak_engine(library: str | None = None) -> Espeak:
    """The process-wide espeak-ng engine for `library` (env GESTURECAST_ESPEAK_LIB, else the system one)."""
    key = library or os.environ.get(LIBRARY_ENV) or DEFAULT_LIBRARY
    if key not in _ENGINES:
        _ENGINES[key] = Espeak(key)
    return _ENGINES[key]


_SUBJECTS = (
    "the teacher",
    "my brother",
    "our team",
    "the old man",
    "a young doctor",
    "the engineers",
    "my neighbour",
    "the children",
    "the manager",
    "everyone here",
    "the pilot",
    "her sister",
    "the farmer",
    "this company",
    "the students",
    "my friend",
    "the driver",
    "a stranger",
    "the committee",
    "the artist",
    "you",
    "we",
    "they",
)
_VERBS = (
    "found",
    "built",
    "sold",
    "painted",
    "explained",
    "carried",
    "opened",
    "fixed",
    "forgot",
    "described",
    "wanted",
    "bought",
    "moved",
    "cleaned",
    "planned",
    "finished",
    "changed",
    "followed",
    "measured",
    "shared",
    "lost",
    "watched",
    "tested",
    "visited",
    "ordered",
    "answered",
    "remembered",
    "borrowed",
    "delivered",
)
_ADJECTIVES = (
    "small",
    "heavy",
    "strange",
    "beautiful",
    "old",
    "bright",
    "simple",
    "enormous",
    "quiet",
    "broken",
    "wonderful",
    "expensive",
    "tiny",
    "green",
    "difficult",
    "important",
    "famous",
    "careful",
    "wooden",
)
_NOUNS = (
    "house",
    "bridge",
    "letter",
    "garden",
    "machine",
    "problem",
    "boat",
    "picture",
    "story",
    "window",
    "market",
    "plan",
    "road",
    "song",
    "table",
    "mountain",
    "engine",
    "report",
    "river",
    "kitchen",
    "idea",
    "computer",
    "village",
    "map",
    "book",
    "door",
    "camera",
    "question",
    "message",
    "bicycle",
)
_ADVERBIALS = (
    "yesterday",
    "last summer",
    "every morning",
    "after lunch",
    "in the evening",
    "before the storm",
    "near the station",
    "on the other side",
    "without any help",
    "very slowly",
    "right away",
    "at night",
    "in the city",
    "by the river",
    "with great care",
    "for a long time",
    "twice a week",
    "again",
)
_OPENERS = ("well", "so", "honestly", "you know", "actually", "and then", "but", "of course", "look")
_QUESTION_STARTS = ("did", "why did", "when did", "how did", "where did")
_QUESTION_VERBS = ("find", "build", "sell", "explain", "carry", "open", "fix", "forget", "buy", "move", "share", "test")
_CLOSERS = ("I think", "believe me", "right", "as far as I know", "in the end", "more or less")


def _pick(rng: np.random.Generator, items: tuple[str, ...]) -> str:
    """One item, uniformly."""
    return items[int(rng.integers(len(items)))]


def _object(rng: np.random.Generator) -> str:
    """A noun phrase: article, optional adjective, noun."""
    adjective = _pick(rng, _ADJECTIVES) + " " if rng.random() < 0.6 else ""
    return f"{_pick(rng, ('the', 'a', 'that', 'our', 'my'))} {adjective}{_pick(rng, _NOUNS)}"


def _capitalised(text: str) -> str:
    """Text with its first letter upper-cased (the rest untouched, so 'I' stays upper-case)."""
    return text[:1].upper() + text[1:]


def make_sentence(rng: np.random.Generator) -> str:
    """One sentence from the built-in grammar: statements, questions, lists, with openers and closers."""
    kind = rng.random()
    if kind < 0.5:
        text = f"{_pick(rng, _SUBJECTS)} {_pick(rng, _VERBS)} {_object(rng)}"
        if rng.random() < 0.6:
            text += f" {_pick(rng, _ADVERBIALS)}"
    elif kind < 0.7:
        return _capitalised(
            f"{_pick(rng, _QUESTION_STARTS)} {_pick(rng, _SUBJECTS)} {_pick(rng, _QUESTION_VERBS)} {_object(rng)}?"
        )
    elif kind < 0.85:
        items = [_object(rng) for _ in range(int(rng.integers(3, 5)))]
        text = f"{_pick(rng, _SUBJECTS)} {_pick(rng, _VERBS)} {', '.join(items[:-1])}, and {items[-1]}"
    else:
        first = f"{_pick(rng, _SUBJECTS)} {_pick(rng, _VERBS)} {_object(rng)}"
        text = f"{first}, and {_pick(rng, _SUBJECTS)} {_pick(rng, _VERBS)} {_object(rng)}"
    if rng.random() < 0.3:
        text = f"{_pick(rng, _OPENERS)}, {text}"
    if rng.random() < 0.15:
        text = f"{text}, {_pick(rng, _CLOSERS)}"
    return _capitalised(text + ".")


def sample_voice(rng: np.random.Generator) -> VoiceParams:
    """A random voice, speaking rate 130-200 words/min, pitch 30-70 and pitch range 30-90."""
    return VoiceParams(
        voice=_pick(rng, VOICES),
        rate=int(rng.integers(130, 201)),
        pitch=int(rng.integers(30, 71)),
        pitch_range=int(rng.integers(30, 91)),
    )


def _frame_db(audio: np.ndarray, frame: int) -> np.ndarray:
    """Level in dB (re. full scale) of consecutive frames of `frame` samples."""
    count = len(audio) // frame
    rms = np.sqrt(np.mean(audio[: count * frame].reshape(count, frame) ** 2, axis=1) + 1e-12)
    return 20.0 * np.log10(rms)


def _voiced_extent(levels: np.ndarray, threshold: float) -> tuple[int, int]:
    """First and one-past-last frame above `threshold` (0, 0 when none)."""
    voiced = np.flatnonzero(levels > threshold)
    return (int(voiced[0]), int(voiced[-1]) + 1) if len(voiced) else (0, 0)


def _phrase_words(
    text: str, audio: np.ndarray, events: list[tuple[int, int, int, int]], rate: int
) -> list[tuple[float, float, str]]:
    """Words of one phrase as (start s, end s, word): starts at the word events, ends trimmed to voiced audio."""
    data = text.encode("utf-8")
    frame = int(round(_FRAME_S * rate))
    levels = _frame_db(audio, frame)
    threshold = levels.max(initial=-120.0) + _SILENCE_DB
    marks = [(s, p, n) for kind, p, n, s in events if kind == _EVENT_WORD and n > 0]
    ends = sorted(s for kind, _, n, s in events if kind == _EVENT_END or (kind == _EVENT_WORD and n > 0))
    words = []
    for start, position, length in marks:
        word = data[position - 1 : position - 1 + length].decode("utf-8", "replace").strip(".,?!;: ").lower()
        following = [s for s in ends if s > start]
        stop = min(following[0] if following else len(audio), len(audio))
        _, b = _voiced_extent(levels[start // frame : max(stop // frame, start // frame + 1)], threshold)
        end = start + b * frame if b > 0 else stop
        if word and stop > start:
            words.append((max(start, 0) / rate, max(min(end, stop), start + frame) / rate, word))
    return words


def _trim(audio: np.ndarray, rate: int, margin_s: float = 0.02) -> tuple[int, int]:
    """Sample range of a phrase's audio without its leading and trailing silence (plus a small margin)."""
    frame = int(round(_FRAME_S * rate))
    levels = _frame_db(audio, frame)
    a, b = _voiced_extent(levels, levels.max(initial=-120.0) + _SILENCE_DB - 5.0)
    margin = int(margin_s * rate)
    return max(a * frame - margin, 0), min(b * frame + margin, len(audio))


#: Length range (s) of a listening silence: the speaker stops talking for a while, as a live microphone often does.
LISTENING_S = (2.0, 5.0)


def _pause_length(rng: np.random.Generator, long_fraction: float, listening_fraction: float) -> float:
    """A pause between phrases: with probability listening_fraction a listening silence (LISTENING_S), otherwise
    short (0.15-0.4 s) or, with probability long_fraction, long (0.6-1.6 s). No listening draw when it is 0, so a
    fraction of 0 gives the same bytes as before listening silences existed."""
    if listening_fraction > 0 and rng.random() < listening_fraction:
        return float(rng.uniform(*LISTENING_S))
    return float(rng.uniform(0.6, 1.6) if rng.random() < long_fraction else rng.uniform(0.15, 0.4))


#: Safety bounds against a broken espeak-ng engine state (it is not re-entrant across calls in one process).
_MAX_EVENTS_PER_CALLBACK = 100_000
_MAX_SILENT_PHRASES = 20


def synthesize_speech(
    rng: np.random.Generator,
    duration: float,
    voice: VoiceParams,
    *,
    long_pause_fraction: float = 0.4,
    listening_fraction: float = 0.0,
    lead_in: float = 0.5,
    library: str | None = None,
) -> Speech:
    """Phrases from the grammar spoken by `voice` until about `duration` seconds, with exact pauses.

    `listening_fraction` of the pauses are listening silences of 2-5 s (see `_pause_length`).

    The audio is 16 kHz float32 with a faint noise floor (-70 dBFS) so silence is realistic but clearly silent.
    """
    engine = espeak_engine(library)
    engine.set_voice(voice)
    pieces: list[np.ndarray] = [np.zeros(int(round(lead_in * MODEL_SR)))]
    cursor = len(pieces[0])
    words: list[Word] = []
    phrases: list[tuple[float, float, str]] = []
    pauses: list[tuple[float, float]] = []
    silent_in_a_row = 0
    while cursor < (duration - 1.0) * MODEL_SR or not phrases:
        text = make_sentence(rng)
        raw, events = engine.synth(text)
        a, b = _trim(raw, engine.sample_rate)
        if b <= a:
            silent_in_a_row += 1
            if silent_in_a_row > _MAX_SILENT_PHRASES:
                raise GesturecastError("espeak-ng produced no audio for several phrases in a row (engine state broken)")
            continue
        silent_in_a_row = 0
        shifted = [(kind, p, n, s - a) for kind, p, n, s in events]
        audio = resample(raw[a:b], engine.sample_rate, MODEL_SR)
        start, length = cursor / MODEL_SR, len(audio) / MODEL_SR
        words.extend(
            Word(start + s, start + min(e, length), w)
            for s, e, w in _phrase_words(text, raw[a:b], shifted, engine.sample_rate)
            if s < length
        )
        phrases.append((start, start + length, text))
        silence = np.zeros(int(round(_pause_length(rng, long_pause_fraction, listening_fraction) * MODEL_SR)))
        pieces.extend([audio, silence])
        cursor += len(audio)
        pauses.append((cursor / MODEL_SR, (cursor + len(silence)) / MODEL_SR))
        cursor += len(silence)
    signal = np.concatenate(pieces)
    gain = rng.uniform(0.5, 0.9) / max(np.abs(signal).max(), 1e-9)
    signal = signal * gain + rng.normal(0.0, 10 ** (-70 / 20), len(signal))
    return Speech(signal.astype(np.float32), words, phrases, pauses, MODEL_SR, voice)
