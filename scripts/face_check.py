"""Measure the live face on real speech and print the figures: mouth opening against the speech envelope, the mouth
in pauses, the dominant vowel on labelled vowels, smoothness, blink intervals, gaze, and the cost per frame.

The signal: the two ARCTIC sentences in turn with pauses of their own room tone between them (seeded lengths from
PAUSES_S), for --minutes; it is fed through `LiveFace` block by block exactly as the live loop does. With --wav, any
recording instead (the ZEGGS takes, say): the mouth against the envelope, the mouth in the recording's own pauses
(from --words, a TextGrid or other word timings, else from its energy) and the smoothness; no labelled vowels.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import soundfile as sf

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.core.expressions import FACE_INDEX, VOWELS
from gesturecast.model.evaluation.reference import read_pauses
from gesturecast.model.features.audio_io import load_audio
from gesturecast.model.features.speech_features import SpeechFeatureConfig, num_frames, pose_frame_index
from gesturecast.stream.live.face import LiveFace

SR, FPS = 16000, 30
PAUSES_S = (0.4, 2.5)
MIN_MINUTES = 0.15
#: Frames of a pause skipped before the mouth must be shut: the 50 ms window still holds speech, then the release.
PAUSE_GRACE_S = 0.1
#: ARPAbet vowels by the VRM vowel whose mouth shape they take.
ARPABET = {
    "aa": "aa", "ae": "aa", "ah": "aa", "ax": "aa", "aw": "aa", "ay": "aa",
    "iy": "ih", "ih": "ih", "ix": "ih",
    "uw": "ou", "uh": "ou", "ux": "ou",
    "eh": "ee", "ey": "ee", "er": "ee", "axr": "ee",
    "ao": "oh", "ow": "oh", "oy": "oh",
}  # fmt: skip


def read_phones(path: Path) -> list[tuple[float, float, str]]:
    """(start s, end s, phone) of an HTS full-context label file (times in 100 ns units)."""
    phones = []
    for line in path.read_text().splitlines():
        start, end, label = line.split(maxsplit=2)
        phones.append((int(start) * 1e-7, int(end) * 1e-7, label.split("-", 1)[1].split("+", 1)[0]))
    return phones


def build_signal(folder: Path, minutes: float, seed: int) -> tuple[np.ndarray, list[tuple[float, float]], list[float]]:
    """The test signal, its pauses (start, end s) and the start times of each a0009 sentence."""
    a7, a9 = (sf.read(folder / name, dtype="float64")[0] for name in ("arctic_a0007.wav", "arctic_a0009.wav"))
    lead = int(read_phones(folder / "arctic_a0009_phone.lab")[0][1] * SR)
    tone = a9[:lead]
    rng = np.random.default_rng(seed)
    parts, pauses, starts, total, turn = [], [], [], 0, 0
    while total < minutes * 60 * SR:
        clip = (a7, a9)[turn % 2]
        if turn % 2:
            starts.append(total / SR)
        pause = np.resize(tone, int(rng.uniform(*PAUSES_S) * SR))
        parts += [clip, pause]
        pauses.append(((total + len(clip)) / SR, (total + len(clip) + len(pause)) / SR))
        total += len(clip) + len(pause)
        turn += 1
    return np.concatenate(parts), pauses, starts


def run_face(signal: np.ndarray, block: int, seed: int) -> tuple[np.ndarray, float]:
    """Every frame's face values through LiveFace in blocks of `block` samples, and the mean CPU time per frame (ms)."""
    cfg, face = SpeechFeatureConfig(), LiveFace(FPS, seed)
    frames = num_frames(len(signal), cfg)
    needed = pose_frame_index(np.arange(frames), cfg)[1] * cfg.hop
    out, k, spent = np.zeros((frames, len(face.values))), 0, 0.0
    for start in range(0, len(signal), block):
        chunk = signal[start : start + block]
        began = time.process_time()
        face.hear(chunk)
        while k < frames and needed[k] <= start + len(chunk):
            face.fill(k, out[k])
            k += 1
        spent += time.process_time() - began
    return out, 1000.0 * spent / frames


def frame_costs(signal: np.ndarray, seed: int) -> tuple[float, float]:
    """p50 and p99 (us) of one frame's face as the live loop pays it: `hear` of exactly the samples that complete
    the frame, then `fill`."""
    cfg, face = SpeechFeatureConfig(), LiveFace(FPS, seed)
    ends = pose_frame_index(np.arange(num_frames(len(signal), cfg)), cfg)[1] * cfg.hop
    out, costs, start = np.zeros(len(face.values)), [], 0
    for k, end in enumerate(ends):
        began = time.perf_counter()
        face.hear(signal[start:end])
        face.fill(k, out)
        costs.append(time.perf_counter() - began)
        start = end
    p50, p99 = np.percentile(costs, [50, 99]) * 1e6
    return float(p50), float(p99)


def envelope(signal: np.ndarray, frames: int) -> np.ndarray:
    """RMS of the 50 ms of audio ending at each frame's last sample."""
    cfg = SpeechFeatureConfig()
    ends = pose_frame_index(np.arange(frames), cfg)[1] * cfg.hop
    squares = np.concatenate([[0.0], np.cumsum(signal**2)])
    starts = np.maximum(ends - cfg.n_fft, 0)
    return np.sqrt((squares[ends] - squares[starts]) / cfg.n_fft)


def best_lag_r(x: np.ndarray, y: np.ndarray, lags: int = 2) -> tuple[float, int]:
    """The largest Pearson r of x[t] with y[t + lag] over |lag| <= lags, and that lag."""
    best = (-1.0, 0)
    for lag in range(-lags, lags + 1):
        a, b = (x[: len(x) - lag], y[lag:]) if lag >= 0 else (x[-lag:], y[: len(y) + lag])
        best = max(best, (float(np.corrcoef(a, b)[0, 1]), lag))
    return best


def vowel_scores(values: np.ndarray, phones: list[tuple[float, float, str]], starts: list[float]) -> dict[str, float]:
    """Accuracy of the dominant vowel on labelled vowel segments; chance, majority-class share, balanced accuracy."""
    truth, guess = [], []
    for offset in starts:
        for begin, end, phone in phones:
            if phone not in ARPABET:
                continue
            first = int(np.ceil((offset + begin + 0.025) * FPS))
            last = max(first + 1, int(np.ceil((offset + end + 0.025) * FPS)))
            if last > len(values):
                continue
            mean = values[first:last, [FACE_INDEX[v] for v in VOWELS]].mean(axis=0)
            truth.append(ARPABET[phone])
            guess.append(VOWELS[int(mean.argmax())])
    truth_a, guess_a = np.array(truth), np.array(guess)
    classes = sorted(set(truth))
    return {
        "segments": sum(phone in ARPABET for _, _, phone in phones),
        "accuracy": float((truth_a == guess_a).mean()),
        "majority": max(float((truth_a == c).mean()) for c in classes),
        "balanced": float(np.mean([(guess_a[truth_a == c] == c).mean() for c in classes])),
        "chance": 1.0 / len(VOWELS),
    }


def smoothness(opening: np.ndarray) -> dict[str, float]:
    """Direction changes of the opening per second, and the share of frames in a frame-by-frame zigzag (the change
    flipping sign two frames running, each step over 0.005)."""
    step = np.diff(opening)
    moving = np.abs(step) > 0.005
    sign = np.sign(step)
    flips = (sign[1:] * sign[:-1] < 0) & moving[1:] & moving[:-1]
    zigzag = flips[1:] & flips[:-1]
    return {"changes_per_s": float(flips.sum() / (len(opening) / FPS)), "zigzag_share": float(zigzag.mean())}


def blink_stats(values: np.ndarray, pauses: list[tuple[float, float]]) -> dict[str, float]:
    """Blink intervals (s) and how much likelier a blink is in the second after a phrase ends than on average."""
    blink = values[:, FACE_INDEX["blink"]]
    starts = np.flatnonzero((blink[1:] > 0) & (blink[:-1] == 0)) + 1
    intervals = np.diff(starts) / FPS
    after = np.zeros(len(blink), bool)
    for begin, _ in pauses:
        after[int(begin * FPS) : int((begin + 1.0) * FPS)] = True
    rate_after = np.isin(starts, np.flatnonzero(after)).sum() / max(after.sum(), 1)
    return {
        "blinks": float(len(starts)),
        "median_s": float(np.median(intervals)),
        "min_s": float(intervals.min()),
        "phrase_end_ratio": float(rate_after / (len(starts) / len(blink))),
        "peak": float(blink.max()),
    }


def measure(speech: Path, minutes: float, block: int, seed: int) -> list[str]:
    """The figures of the face over `minutes` of the ARCTIC clips in folder `speech`, as printed lines."""
    if not (speech / "arctic_a0009_phone.lab").is_file():
        raise GesturecastError(f"{speech}: the ARCTIC clips and arctic_a0009_phone.lab are not there")
    if not minutes >= MIN_MINUTES or block <= 0:
        raise GesturecastError(f"--minutes must be at least {MIN_MINUTES} (both sentences) and --block positive")
    lines: list[str] = []
    signal, pauses, starts = build_signal(speech, minutes, seed)
    values, cost = run_face(signal, block, seed)
    opening = values[:, FACE_INDEX["mouthOpen"]]
    r, lag = best_lag_r(opening, envelope(signal, len(values)))
    shut = [opening[int((a + PAUSE_GRACE_S) * FPS) : int(b * FPS)].max() for a, b in pauses if b - a > 0.3]
    vowels = vowel_scores(values, read_phones(speech / "arctic_a0009_phone.lab"), starts)
    smooth, blinks = smoothness(opening), blink_stats(values, pauses)
    vowel_zigzag = max(smoothness(values[:, FACE_INDEX[v]])["zigzag_share"] for v in VOWELS)
    lines.append(
        f"signal: {len(signal) / SR / 60:.1f} min of ARCTIC speech, {len(pauses)} pauses, {len(values)} frames"
    )
    lines.append(
        f"mouth opening vs envelope: r = {r:.3f} at the best lag, {lag:+d} frames (negative: the opening trails) "
        "(target >= 0.6)"
    )
    lines.append(f"mouth in pauses > 0.3 s (after {PAUSE_GRACE_S:.1f} s): max {max(shut):.4f} (target <= 0.05)")
    lines.append(
        f"dominant vowel on {vowels['segments']} labelled vowels x {len(starts)} sentences: accuracy "
        f"{vowels['accuracy']:.3f}, chance {vowels['chance']:.2f} (target >= {2 * vowels['chance']:.2f}); "
        f"majority-class share {vowels['majority']:.3f}, balanced accuracy {vowels['balanced']:.3f}"
    )
    lines.append(
        f"smoothness of the opening: {smooth['changes_per_s']:.1f} direction changes/s, zigzag share "
        f"{smooth['zigzag_share']:.4f}; largest zigzag share of a vowel {vowel_zigzag:.4f}"
    )
    lines.append(
        f"blinks: {blinks['blinks']:.0f}, interval median {blinks['median_s']:.2f} s, min {blinks['min_s']:.2f} s, "
        f"peak {blinks['peak']:.2f}; rate in the second after a phrase ends x{blinks['phrase_end_ratio']:.2f}"
    )
    look = values[:, [FACE_INDEX[n] for n in ("lookUp", "lookDown", "lookLeft", "lookRight")]].max(axis=1)
    in_pause = np.zeros(len(values), bool)
    for a, b in pauses:
        in_pause[int(a * FPS) : int(b * FPS)] = True
    lines.append(
        f"gaze: mean largest look expression {look[~in_pause].mean():.3f} while speaking, "
        f"{look[in_pause].mean():.3f} in pauses"
    )
    p50, p99 = frame_costs(signal, seed)
    lines.append(
        f"cost: {cost * 1000:.1f} us of CPU per frame (hear + fill, blocks of {block} samples); per frame "
        f"(hear of the frame's samples + fill) p50 {p50:.1f} us, p99 {p99:.1f} us"
    )
    return lines


def measure_recording(wav: Path, words: Path | None, block: int, seed: int) -> list[str]:
    """The figures of the face on one recording that has no phone labels, as printed lines."""
    audio = load_audio(wav)
    signal = audio.astype(np.float64)
    pauses, source = read_pauses(wav, audio, words)  # as `evaluate --reference` finds them
    values, _ = run_face(signal, block, seed)
    opening = values[:, FACE_INDEX["mouthOpen"]]
    r, lag = best_lag_r(opening, envelope(signal, len(values)))
    shut = [opening[int((a + PAUSE_GRACE_S) * FPS) : int(b * FPS)].max() for a, b in pauses if b - a > 0.3]
    smooth = smoothness(opening)
    vowel_zigzag = max(smoothness(values[:, FACE_INDEX[v]])["zigzag_share"] for v in VOWELS)
    return [
        f"signal: {wav.name}, {len(signal) / SR:.1f} s, {len(shut)} pauses over 0.3 s (from the {source}), "
        f"{len(values)} frames",
        f"mouth opening vs envelope: r = {r:.3f} at the best lag, {lag:+d} frames (target >= 0.6)",
        f"mouth in pauses > 0.3 s (after {PAUSE_GRACE_S:.1f} s): max {max(shut):.4f} (target <= 0.05)"
        if shut
        else "mouth in pauses > 0.3 s: the recording has none",
        f"smoothness of the opening: {smooth['changes_per_s']:.1f} direction changes/s, zigzag share "
        f"{smooth['zigzag_share']:.4f}; largest zigzag share of a vowel {vowel_zigzag:.4f}",
    ]


def main() -> int:
    """Parse the options, print the figures; a bad option or folder is one line on stderr and exit code 2."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--speech", type=Path, default=Path(__file__).resolve().parents[1] / "tests/data/speech")
    parser.add_argument("--minutes", type=float, default=10.0, help="length of the test signal")
    parser.add_argument("--block", type=int, default=160, help="samples per audio block fed to the face")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--wav", type=Path, help="instead: measure on this recording (no labelled vowels)")
    parser.add_argument("--words", type=Path, help="with --wav: word timings (TextGrid, TSV, JSON) for its pauses")
    args = parser.parse_args()
    try:
        if args.wav is not None:
            lines = measure_recording(args.wav, args.words, args.block, args.seed)
        else:
            lines = measure(args.speech, args.minutes, args.block, args.seed)
    except GesturecastError as exc:
        print(f"face_check: error: {exc}", file=sys.stderr)
        return 2
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
