"""The avatar's face in the live loop: visemes from the audio the engine hears, blinks and gaze, per frame.

The engine hands every audio block here as it hears it (before the generator), and asks for frame k's face when
it fills frame k: the visemes read the 50 ms of audio ending at the frame's last sample, the same samples its
pose and audio level depend on, so the face adds no look-ahead. Samples are kept in a fixed mirrored ring
(RING_S seconds, so a window is always contiguous); nothing grows with the stream's length. The mouth gain (a live
control) scales the published mouth opening and visemes, clipped to [0, 1]; blinks and gaze follow the ungained mouth.
The gaze target (a live control too) is the point in [-1, 1]² the eyes hold instead of the camera (EyeModel).
"""

from __future__ import annotations

import numpy as np

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.core.expressions import FACE_NAMES, VOWELS
from gesturecast.model.features.eyes import EYE_NAMES, EyeModel
from gesturecast.model.features.speech_features import SpeechFeatureConfig, pose_frame_index_scalar
from gesturecast.model.features.visemes import VisemeTracker, window_cues
from gesturecast.stream.wire.ws_protocol import MAX_GAZE, MAX_MOUTH_GAIN

#: Seconds of audio kept: more than any frame waits between being heard and being filled.
RING_S = 2.0
_VOWELS = slice(0, len(VOWELS))
_EYES = slice(len(VOWELS), len(VOWELS) + len(EYE_NAMES))
_OPEN = FACE_NAMES.index("mouthOpen")


def check_mouth_gain(value: float) -> float:
    """`value` as a float when it is a number in [0, MAX_MOUTH_GAIN], else GesturecastError (NaN included)."""
    if isinstance(value, bool) or not 0.0 <= float(value) <= MAX_MOUTH_GAIN:
        raise GesturecastError(f"mouth gain must be a number from 0 to {MAX_MOUTH_GAIN:g}, got {value}")
    return float(value)


def check_gaze(x: float, y: float) -> tuple[float, float]:
    """(`x`, `y`) as floats when both are numbers in [-MAX_GAZE, MAX_GAZE], else GesturecastError (NaN included)."""
    for value in (x, y):
        if isinstance(value, bool) or not -MAX_GAZE <= float(value) <= MAX_GAZE:
            raise GesturecastError(f"gaze x and y must be numbers from -{MAX_GAZE:g} to {MAX_GAZE:g}, got {x}, {y}")
    return float(x), float(y)


class LiveFace:
    """One avatar's face: `hear` its audio as it comes, `fill` frame k's FACE_NAMES values into an array;
    `mouth_gain` (see `set_mouth_gain`) multiplies the mouth's values it fills, `gaze` (see `set_gaze`) is the
    point the eyes hold."""

    def __init__(
        self,
        fps: float,
        seed: int = 0,
        cfg: SpeechFeatureConfig | None = None,
        mouth_gain: float = 1.0,
        gaze: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        self.mouth_gain = check_mouth_gain(mouth_gain)
        self.cfg = cfg or SpeechFeatureConfig(fps=int(fps))
        self.visemes = VisemeTracker(fps, self.cfg)
        self.eyes = EyeModel(fps, seed)
        self.eyes.set_target(*check_gaze(*gaze))
        self._size = int(RING_S * self.cfg.sr)
        self._ring = np.zeros(2 * self._size)
        self.values = np.zeros(len(FACE_NAMES))
        self._window = np.zeros(self.cfg.n_fft)
        self.reset()

    def reset(self) -> None:
        """No audio heard, mouth shut, eyes at their seeded start."""
        self._ring[:] = 0.0
        self._heard = 0
        self._last = -1
        self.visemes.reset()
        self.eyes.reset()
        self.values[:] = 0.0

    def set_mouth_gain(self, gain: float) -> None:
        """Multiply the mouth opening and the visemes by `gain` in [0, MAX_MOUTH_GAIN] from the next fill on."""
        self.mouth_gain = check_mouth_gain(gain)

    @property
    def gaze(self) -> tuple[float, float]:
        """The point the eyes hold: x towards the avatar's own left, y up, each in [-1, 1]; (0, 0) is the camera."""
        return self.eyes.target

    def set_gaze(self, x: float, y: float) -> None:
        """Hold the point (`x`, `y`) in [-MAX_GAZE, MAX_GAZE]² from the next fill on (the eyes move there smoothly)."""
        self.eyes.set_target(*check_gaze(x, y))

    def hear(self, samples: np.ndarray) -> None:
        """Keep the latest samples (16 kHz mono) of a block the engine heard (non-finite ones as silence, so one bad
        sample cannot leave the face NaN for good)."""
        block = np.asarray(samples, dtype=np.float64).reshape(-1)
        kept = np.nan_to_num(block[-self._size :], nan=0.0, posinf=0.0, neginf=0.0)  # a copy: never the caller's
        start = (self._heard + len(block) - len(kept)) % self._size
        first = min(len(kept), self._size - start)
        for offset in (0, self._size):
            self._ring[offset + start : offset + start + first] = kept[:first]
            self._ring[offset : offset + len(kept) - first] = kept[first:]
        self._heard += len(block)

    def window(self, end: int) -> np.ndarray:
        """The n_fft samples before sample `end` (zeros before the stream's start, where not heard yet or where
        already overwritten)."""
        n = self.cfg.n_fft
        start = max(end - n, 0)
        if end - n >= 0 and end <= self._heard and start >= self._heard - self._size:
            return self._ring_slice(start, end)
        self._window[:] = 0.0
        if 0 < end <= self._heard and start >= self._heard - self._size:
            self._window[n - end :] = self._ring_slice(0, end)
        return self._window

    def _ring_slice(self, start: int, end: int) -> np.ndarray:
        """Samples [start, end) of the stream, a view of the mirrored ring."""
        offset = start % self._size
        return self._ring[offset : offset + end - start]

    def fill(self, index: int, out: np.ndarray) -> np.ndarray:
        """Frame `index`'s face into `out` (FACE_NAMES order), the mouth's values times the mouth gain and clipped to
        [0, 1]; a frame already filled gets the same values again."""
        if index > self._last:
            self._last = index
            end = pose_frame_index_scalar(index, self.cfg)[1] * self.cfg.hop
            mouth = self.visemes.step(window_cues(self.window(end), self.cfg))
            self.values[_VOWELS] = mouth[: len(VOWELS)]
            self.values[_OPEN] = mouth[-1]
            self.values[_EYES] = self.eyes.step(mouth[-1])
        out[:] = self.values
        if self.mouth_gain != 1.0:
            for mouth in (out[_VOWELS], out[_OPEN : _OPEN + 1]):  # views: scaled in place
                mouth *= self.mouth_gain
                np.clip(mouth, 0.0, 1.0, out=mouth)
        return out
