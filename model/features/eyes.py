"""Blinks and gaze for a talking avatar, per frame, from whether it is speaking: seeded, fixed-size state.

Blinks: intervals drawn from a log-normal (median BLINK_MEDIAN_S), at least MIN_BLINK_GAP_S apart start to start;
a phrase end (speech followed by PHRASE_GAP_S of silence) brings the next blink forward to within PHRASE_BLINK_S
with PHRASE_BLINK_P, and so does a large gaze shift. Each blink is a closing-opening curve of BLINK_CLOSE_S +
BLINK_OPEN_S (closing faster).
Gaze: small yaw and pitch angles of the eyes (degrees; yaw > 0 towards the avatar's own left, pitch > 0 up). While
speaking it holds the camera with micro-saccades (a new small target every SACCADE_MEDIAN_S or so, reached within
SACCADE_S); after PAUSE_S of silence it may look away a little (up or aside, "thinking") and comes back to the
camera when speech resumes or after a while. A gaze target (`set_target`, x and y in [-1, 1]; 0, 0 the camera)
moves the point held, at most TARGET_SPEED_DEG_S like a saccade: x = 1 is FULL_LOOK_DEG to the avatar's own left
(lookLeft), y = 1 as far up (lookUp); the saccades and look-aways happen around it. The outputs are the VRM
expressions blink, lookUp, lookDown, lookLeft and lookRight, each in [0, 1] (an angle of FULL_LOOK_DEG is 1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

BLINK_MEDIAN_S = 4.0
BLINK_SIGMA = 0.55  # of the log-normal of the intervals
MIN_BLINK_GAP_S = 0.3
BLINK_CLOSE_S = 0.07
BLINK_OPEN_S = 0.13
PHRASE_GAP_S = 0.25
PHRASE_BLINK_P = 0.5
PHRASE_BLINK_S = (0.0, 0.3)
#: A gaze shift this large (degrees) brings a blink forward with this probability.
SHIFT_BLINK_DEG = 4.0
SHIFT_BLINK_P = 0.5
SACCADE_MEDIAN_S = 1.4
SACCADE_SIGMA = 0.5
SACCADE_S = 0.03  # time constant of the eyes' move to a new target
FIXATION_SPREAD_DEG = (1.2, 0.8)  # yaw, pitch: standard deviations of the micro-saccades around the camera
PAUSE_S = 0.5
LOOK_AWAY_P = 0.6
LOOK_AWAY_DEG = (5.0, 10.0)  # range of the look-away's size
LOOK_AWAY_HOLD_S = (1.2, 3.0)
FULL_LOOK_DEG = 20.0
#: How fast the point held moves to a new gaze target (degrees per second): 20 degrees take 0.1 s.
TARGET_SPEED_DEG_S = 200.0
#: Voice activity over which a frame counts as speech, and under which it counts as silence (hysteresis).
SPEAKING_ON, SPEAKING_OFF = 0.15, 0.05
#: Output order of `EyeModel.out`.
EYE_NAMES = ("blink", "lookUp", "lookDown", "lookLeft", "lookRight")


@dataclass
class EyeState:
    """Everything an EyeModel remembers between frames (frame counts, angles in degrees)."""

    frame: int = 0
    next_blink: int = 0  # frame at which the next blink starts
    last_blink: int = -(10**9)
    blink_step: int = -1  # frame within the running blink, -1 when none runs
    yaw: float = 0.0
    pitch: float = 0.0
    target_yaw: float = 0.0  # of the saccade or look-away, about the point held
    target_pitch: float = 0.0
    next_saccade: int = 0
    speaking: bool = False
    spoken: bool = False  # whether there was any speech yet (a phrase can end)
    silent_frames: int = 0
    looking_away: bool = False
    look_back: int = 0  # frame at which a look-away ends by itself
    centre_yaw: float = 0.0  # the point held (the camera or the gaze target), on its way to the target
    centre_pitch: float = 0.0


def blink_curve(fps: float) -> np.ndarray:
    """The blink's values frame by frame: smoothstep closing to 1, then a longer smoothstep opening to 0."""
    close, opening = max(1, round(BLINK_CLOSE_S * fps)), max(1, round(BLINK_OPEN_S * fps))
    rise = np.arange(1, close + 1) / close
    fall = np.arange(1, opening + 1) / opening
    curve = np.concatenate([rise * rise * (3 - 2 * rise), 1 - fall * fall * (3 - 2 * fall)])
    curve.setflags(write=False)
    return curve


class EyeModel:
    """Blinks and gaze of one avatar; `step` once per frame with its voice activity in [0, 1]."""

    def __init__(self, fps: float = 30.0, seed: int = 0) -> None:
        self.fps, self.seed = fps, seed
        self._curve = blink_curve(fps)
        self._gap = max(1, math.ceil(MIN_BLINK_GAP_S * fps))
        self._pause = round(PAUSE_S * fps)
        self._phrase_gap = max(1, round(PHRASE_GAP_S * fps))
        self._follow = 1.0 - math.exp(-1.0 / (fps * SACCADE_S))
        self._target_step = TARGET_SPEED_DEG_S / fps
        self.target = (0.0, 0.0)
        self.out = np.zeros(len(EYE_NAMES))
        self.reset()

    def reset(self) -> None:
        """Back to the state right after construction (same seed: the same blinks and glances again), holding the
        gaze target at once."""
        self._rng = np.random.default_rng(self.seed)
        self.state = EyeState()
        self.state.centre_yaw, self.state.centre_pitch = (FULL_LOOK_DEG * v for v in self.target)
        self.state.next_blink = self._interval(BLINK_MEDIAN_S, BLINK_SIGMA)
        self.state.next_saccade = self._interval(SACCADE_MEDIAN_S, SACCADE_SIGMA)
        self.out[:] = 0.0

    def set_target(self, x: float, y: float) -> None:
        """Hold the point (`x` towards the avatar's own left, `y` up; each in [-1, 1], clipped) instead of the camera
        from now on; the eyes move there within a few frames."""
        self.target = (min(max(float(x), -1.0), 1.0), min(max(float(y), -1.0), 1.0))

    def _interval(self, median_s: float, sigma: float) -> int:
        """A log-normal interval in frames (at least one)."""
        return max(1, round(median_s * self.fps * math.exp(sigma * float(self._rng.standard_normal()))))

    def step(self, voice: float) -> np.ndarray:
        """Advance one frame; returns `out` (blink, lookUp, lookDown, lookLeft, lookRight; in place, not a copy)."""
        s = self.state
        s.speaking = voice > SPEAKING_ON or (s.speaking and voice > SPEAKING_OFF)
        s.spoken |= s.speaking
        s.silent_frames = 0 if s.speaking else s.silent_frames + 1
        if s.spoken and s.silent_frames == self._phrase_gap and self._rng.random() < PHRASE_BLINK_P:
            self._blink_soon(*PHRASE_BLINK_S)
        self._gaze(s)
        self._blink(s)
        yaw, pitch = s.yaw / FULL_LOOK_DEG, s.pitch / FULL_LOOK_DEG
        self.out[1] = min(max(0.0, pitch), 1.0)
        self.out[2] = min(max(0.0, -pitch), 1.0)
        self.out[3] = min(max(0.0, yaw), 1.0)
        self.out[4] = min(max(0.0, -yaw), 1.0)
        s.frame += 1
        return self.out

    def _blink_soon(self, low_s: float, high_s: float) -> None:
        """Bring the next blink forward to a moment `low_s`..`high_s` from now (never closer than the gap allows)."""
        s = self.state
        soon = s.frame + round(self._rng.uniform(low_s, high_s) * self.fps)
        s.next_blink = max(min(s.next_blink, soon), s.last_blink + self._gap)

    def _blink(self, s: EyeState) -> None:
        """Run the blink curve; start a blink when its frame comes."""
        if s.blink_step < 0 and s.frame >= s.next_blink:
            s.blink_step, s.last_blink = 0, s.frame
            s.next_blink = s.frame + max(self._gap, self._interval(BLINK_MEDIAN_S, BLINK_SIGMA))
        if s.blink_step >= 0:
            self.out[0] = self._curve[s.blink_step]
            s.blink_step = s.blink_step + 1 if s.blink_step + 1 < len(self._curve) else -1
        else:
            self.out[0] = 0.0

    def _gaze(self, s: EyeState) -> None:
        """Pick new targets (micro-saccades, look-aways, looks back, all about the point held), move the point held
        towards the gaze target and the eyes towards both."""
        if s.looking_away and (s.speaking or s.frame >= s.look_back):
            s.looking_away = False
            self._retarget(s, *(self._rng.normal(0.0, FIXATION_SPREAD_DEG)))
        elif not s.looking_away and s.silent_frames == self._pause and self._rng.random() < LOOK_AWAY_P:
            size = self._rng.uniform(*LOOK_AWAY_DEG)
            angle = self._rng.uniform(-0.25 * math.pi, 1.25 * math.pi)  # up or aside, rarely down
            s.looking_away = True
            s.look_back = s.frame + round(self._rng.uniform(*LOOK_AWAY_HOLD_S) * self.fps)
            self._retarget(s, size * math.cos(angle), size * math.sin(angle))
        elif not s.looking_away and s.frame >= s.next_saccade:
            self._retarget(s, *(self._rng.normal(0.0, FIXATION_SPREAD_DEG)))
        goal_yaw, goal_pitch = FULL_LOOK_DEG * self.target[0], FULL_LOOK_DEG * self.target[1]
        distance = math.hypot(goal_yaw - s.centre_yaw, goal_pitch - s.centre_pitch)
        move = min(1.0, self._target_step / distance) if distance > 0.0 else 0.0
        s.centre_yaw += move * (goal_yaw - s.centre_yaw)
        s.centre_pitch += move * (goal_pitch - s.centre_pitch)
        s.yaw += self._follow * (s.centre_yaw + s.target_yaw - s.yaw)
        s.pitch += self._follow * (s.centre_pitch + s.target_pitch - s.pitch)

    def _retarget(self, s: EyeState, yaw: float, pitch: float) -> None:
        """A new gaze target; a large shift may bring a blink with it; the next micro-saccade is drawn."""
        shift = math.hypot(yaw - s.target_yaw, pitch - s.target_pitch)
        if shift > SHIFT_BLINK_DEG and self._rng.random() < SHIFT_BLINK_P:
            self._blink_soon(0.0, 0.1)
        s.target_yaw, s.target_pitch = float(yaw), float(pitch)
        s.next_saccade = s.frame + self._interval(SACCADE_MEDIAN_S, SACCADE_SIGMA)
