"""Per-hand gesture planning for the procedural corpus, and each hand's keyframes.

Each prominence may get a gesture: two-handed (a share set by the symmetry axis) when both hands are free, else
one-handed on the hand chosen by handedness (or the other hand when that one is busy), so one hand can beat while
the other holds. Gestures come in families (beats, pointing, open-palm presenting, lateral sweeps, frames,
shrugs, self-touch) placed in a wide space around the chest. Between its gestures a hand holds its last pose,
sagging slowly; it retracts only when idle for long: to a "rest-ready" pose in front of the belly, or fully to
rest in long pauses.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gesturecast.model.synth.curves import lerp
from gesturecast.model.synth.style import Style

HANDS = ("left", "right")
KINDS = ("beat", "point", "presentation", "sweep", "container", "shrug", "self_touch")
ONE_HANDED = ("beat", "point", "presentation", "sweep", "self_touch")
#: Stroke duration of each kind relative to the style's base (larger movements take longer).
STROKE_SCALE = {
    "beat": 0.7,
    "point": 1.3,
    "presentation": 1.2,
    "sweep": 1.5,
    "container": 1.0,
    "shrug": 1.2,
    "self_touch": 1.4,
}
#: A pause at least this long (s) may bring the hands to rest (a margin above the 2 s that counts as short).
LONG_PAUSE = 2.3
#: A hand idle this long (s) in speech goes to the rest-ready pose.
IDLE_READY = 3.5
_MIN_PREP = 0.15
# Pose vector of one hand (left side; x mirrored for the right): target x (outward), y (up), z (forward) in cm in
# the chest frame, forearm supination, wrist extension, shoulder raise (rad).
REST = np.array([21.0, -37.0, 4.0, 0.0, 0.05, 0.0])
READY = np.array([13.0, -21.0, 23.0, 0.5, 0.1, 0.0])


@dataclass
class GestureEvent:
    """One gesture: its kind, which hands, and its phase times in seconds (retract_end None: no retraction).

    `retract` holds, per hand that retracts after this gesture, (start, end, target) with target "rest" or
    "ready"; `retract_end` and `retract_to` summarise it (the latest end, the fullest target).
    """

    kind: str
    hands: str
    prep_start: float
    stroke_start: float
    stroke_end: float
    hold_end: float
    retract_end: float | None
    strength: float
    retract_to: str | None = None
    retract: dict[str, tuple[float, float, str]] = field(default_factory=dict)

    def involves(self, hand: str) -> bool:
        """Whether `hand` ('left' or 'right') takes part."""
        return self.hands in (hand, "both")

    def as_dict(self) -> dict[str, object]:
        """JSON-ready fields, times rounded to the millisecond."""
        keys = ("kind", "hands", "prep_start", "stroke_start", "stroke_end", "hold_end", "retract_end", "strength")
        out: dict[str, object] = {k: getattr(self, k) for k in keys}
        out["retract_to"] = self.retract_to
        return {k: (round(float(v), 3) if isinstance(v, float) else v) for k, v in out.items()}


def _pauses(phrases: list[tuple[float, float]], duration: float) -> list[tuple[float, float]]:
    """Silences before, between and after the phrases."""
    bounds = [(0.0, 0.0)] + list(phrases) + [(duration, duration)]
    return [(a[1], b[0]) for a, b in zip(bounds, bounds[1:]) if b[0] > a[1]]


def _one_handed_kind(rng: np.random.Generator, style: Style, up: bool) -> str:
    """A one-handed family: mostly beats when the hand is already up, more varied when it starts a unit."""
    weights = np.array([0.55 if up else 0.3, 0.12, 0.14, 0.11 + 0.06 * style.extent, 0.05])
    return ONE_HANDED[int(rng.choice(len(ONE_HANDED), p=weights / weights.sum()))]


def _two_handed_kind(rng: np.random.Generator, phrase_end: bool) -> str:
    """A two-handed family: shrugs close phrases; frames, presenting, sweeps and beats otherwise."""
    if phrase_end and rng.random() < 0.35:
        return "shrug"
    kinds = ("container", "presentation", "beat", "sweep")
    return kinds[int(rng.choice(len(kinds), p=(0.35, 0.25, 0.25, 0.15)))]


def plan_gestures(
    prominences: np.ndarray,
    phrases: list[tuple[float, float]],
    style: Style,
    rng: np.random.Generator,
    duration: float,
) -> list[GestureEvent]:
    """Gestures on prominences, planned hand by hand (each hand's strokes never overlap), then retractions."""
    events: list[GestureEvent] = []
    busy = {h: 0.0 for h in HANDS}
    last_stroke = {h: -10.0 for h in HANDS}
    stroke_base = lerp(0.36, 0.18, style.stroke_speed)
    min_gap = lerp(0.45, 0.16, style.rate)
    chance = lerp(0.6, 1.0, style.rate)
    both_share = lerp(0.02, 0.45, style.symmetry)
    pauses = _pauses(phrases, duration)
    long_pauses = [(a, b) for a, b in pauses if b - a >= LONG_PAUSE]
    for index, (p0, p1) in enumerate(phrases):
        inside = prominences[(prominences[:, 0] >= p0) & (prominences[:, 0] <= p1 + 0.05)] if len(prominences) else []
        following = phrases[index + 1][0] if index + 1 < len(phrases) else duration
        for k, (t, strength) in enumerate(inside):
            carry = k == len(inside) - 1 and following - p1 < LONG_PAUSE  # a held gesture carries the short pause
            if not carry and rng.random() > chance * (0.7 + 0.3 * strength):
                continue
            up = {h: t - busy[h] < IDLE_READY for h in HANDS}
            hands = "both" if rng.random() < both_share else ("right" if rng.random() < style.handedness else "left")
            kind = (
                _two_handed_kind(rng, k == len(inside) - 1)
                if hands == "both"
                else _one_handed_kind(rng, style, up[hands])
            )
            if carry and kind == "beat":
                kind = "presentation"
            stroke = stroke_base * rng.uniform(0.85, 1.15) * STROKE_SCALE[kind]
            prep = lerp(0.28, 0.16, style.stroke_speed) * rng.uniform(0.8, 1.2)
            involved = HANDS if hands == "both" else (hands,)
            if not all(up[h] for h in involved):
                prep *= 1.7
            if kind in ("point", "sweep", "self_touch"):
                prep *= 1.3
            free = [t - stroke - prep >= busy[h] + 0.02 and t - last_stroke[h] >= min_gap for h in HANDS]
            if (
                hands != "both"
                and not free[HANDS.index(hands)]
                and free[1 - HANDS.index(hands)]
                and (carry or rng.random() < 0.6)
            ):
                hands = HANDS[1 - HANDS.index(hands)]
                involved = (hands,)
            if not all(free[HANDS.index(h)] for h in involved):
                continue
            stroke_start = float(t) - stroke
            prep_start = max(stroke_start - prep, max(busy[h] for h in involved) + 0.02)
            if stroke_start - prep_start < _MIN_PREP:
                continue
            hold = rng.uniform(0.05, 0.15) if kind == "beat" and not carry else rng.uniform(0.2, 0.6)
            event = GestureEvent(
                kind, hands, prep_start, stroke_start, float(t), float(t) + hold, None, float(strength)
            )
            events.append(event)
            for h in involved:
                busy[h], last_stroke[h] = event.hold_end, float(t)
    together = [p for p in long_pauses if rng.random() < lerp(0.15, 0.45, 1.0 - style.extent)]
    if long_pauses and not together:  # rest fully at least once a take, in its longest pause
        together = [max(long_pauses, key=lambda p: p[1] - p[0])]
    for hand in HANDS:
        _plan_retractions([e for e in events if e.involves(hand)], hand, long_pauses, together, style, rng, duration)
    for event in events:
        if event.retract:
            event.retract_end = max(end for _, end, _ in event.retract.values())
            event.retract_to = "rest" if any(to == "rest" for *_, to in event.retract.values()) else "ready"
    return events


def _plan_retractions(
    events: list[GestureEvent],
    hand: str,
    long_pauses: list[tuple[float, float]],
    together: list[tuple[float, float]],
    style: Style,
    rng: np.random.Generator,
    duration: float,
) -> None:
    """Retractions of one hand (in place): in long pauses to rest or ready (or, unless both hands retract in that
    pause, `together`, no retraction); to ready when idle in speech."""
    retract = lerp(0.8, 0.45, style.stroke_speed)
    full = lerp(0.2, 0.45, 1.0 - style.extent)
    for index, event in enumerate(events):
        next_prep = events[index + 1].prep_start if index + 1 < len(events) else duration + 10.0
        gap = next_prep - event.hold_end
        pause = next((p for p in long_pauses if p[0] >= event.stroke_end - 0.2 and p[1] <= next_prep + 0.6), None)
        if pause is not None:
            draw = rng.random() * (full + 0.3 if pause in together else 1.0)
            if draw > full + 0.3:
                continue
            start = max(event.hold_end, pause[0] + rng.uniform(0.0, 0.6))
            target = "rest" if draw < full else "ready"
        elif gap > IDLE_READY:
            start, target = event.hold_end + rng.uniform(0.3, 1.0), "ready"
        else:
            continue
        end = start + retract * rng.uniform(0.85, 1.2) * (1.0 if target == "rest" else 0.75)
        if end < next_prep - 0.1:
            event.retract[hand] = (start, end, target)


def gesture_poses(kind: str, style: Style, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Preparation and stroke pose vectors (left-hand side) of one gesture family, drawn in a wide space."""
    amp = lerp(0.55, 1.45, style.extent)
    cy = lerp(-14.0, 12.0, style.height) + rng.normal(0.0, 4.0)
    if rng.random() < lerp(0.0, 0.25, style.height) * amp:
        cy += rng.uniform(10.0, 22.0)  # above the shoulder line
    cz = 25.0 + 8.0 * amp + rng.normal(0.0, 3.0)
    if kind == "beat":
        x = rng.uniform(-8.0, 4.0) if rng.random() < 0.15 else rng.uniform(10.0, 38.0) * amp
        stroke = np.array([x, cy, cz, 0.6, -0.2, 0.0])
        prep = stroke + np.array([1.0, 12.0 + 10.0 * amp, -3.0, 0.0, 0.4, 0.0])
    elif kind == "point":
        stroke = np.array([rng.uniform(14.0, 48.0) * amp, cy + rng.uniform(0.0, 14.0), cz + 12.0 * amp, 0.1, 0.0, 0.0])
        prep = np.array([10.0, cy - 4.0, cz - 4.0, 0.3, 0.1, 0.0])
    elif kind == "presentation":
        stroke = np.array([rng.uniform(22.0, 42.0) * amp, cy + 3.0, cz + 6.0 * amp, 1.4, 0.3, 0.0])
        prep = np.array([8.0, cy - 4.0, cz - 6.0, 0.4, 0.0, 0.0])
    elif kind == "sweep":
        stroke = np.array([rng.uniform(40.0, 52.0) * amp, cy + rng.uniform(-6.0, 4.0), cz, 1.2, 0.2, 0.0])
        prep = np.array([rng.uniform(-8.0, 4.0), cy + 2.0, cz + 4.0, 0.8, 0.0, 0.0])
    elif kind == "container":
        stroke = np.array([8.0 + 8.0 * amp, cy + 4.0, cz + 2.0, 0.2, 0.1, 0.0])
        prep = np.array([16.0 + 12.0 * amp, cy + 8.0, cz, 0.3, 0.2, 0.0])
    elif kind == "shrug":
        stroke = np.array([22.0 + 12.0 * amp, cy - 6.0, cz - 4.0, 1.5, 0.35, 0.2 + 0.1 * amp])
        prep = np.array([14.0, cy - 10.0, cz - 6.0, 0.6, 0.1, 0.0])
    else:
        stroke = np.array([rng.uniform(-4.0, 4.0), rng.uniform(-14.0, -4.0), 14.0, 0.2, 0.5, 0.0])
        prep = np.array([8.0, stroke[1] - 4.0, 22.0, 0.3, 0.2, 0.0])
    jitter = np.concatenate([rng.normal(0.0, 2.5 * amp, 3), rng.normal(0.0, 0.1, 2), [0.0]])
    return prep + jitter, stroke + jitter


def hand_keys(
    events: list[GestureEvent], hand: str, style: Style, rng: np.random.Generator, duration: float
) -> tuple[np.ndarray, np.ndarray]:
    """Keyframe times (K,) and pose vectors (K, 6) of one hand over the take (left-hand coordinates)."""
    ready = READY + np.concatenate([rng.normal(0.0, 2.0, 3), [0.0, 0.0, 0.0]])
    times, poses = [0.0], [REST]
    shared: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for event in events:
        if not event.involves(hand):
            continue
        key = id(event)
        if event.hands == "both":
            if key not in shared:
                shared[key] = gesture_poses(event.kind, style, rng)
            asym = np.concatenate([rng.normal(0.0, [2.0, 4.0, 2.0]), [0.0, 0.0, 0.0]])
            prep, stroke = shared[key][0] + asym, shared[key][1] + asym
        else:
            prep, stroke = gesture_poses(event.kind, style, rng)
        if (
            event.prep_start - times[-1] > 0.4
            and not np.array_equal(poses[-1], REST)
            and not np.array_equal(poses[-1], ready)
        ):
            sag = float(np.clip((event.prep_start - times[-1] - 1.2) / 4.0, 0.0, 0.3))
            times.append(event.prep_start)
            poses.append(poses[-1] + (ready - poses[-1]) * sag)
        hold = stroke + np.array([0.0, -1.5, -1.0, 0.0, 0.05, 0.0]) * rng.uniform(0.5, 1.5)
        for t, pose in (
            (event.prep_start, poses[-1]),
            (event.stroke_start, prep),
            (event.stroke_end, stroke),
            (event.hold_end, hold),
        ):
            if t > times[-1] + 1e-3:
                times.append(t)
                poses.append(pose)
        if hand in event.retract:
            start, end, target = event.retract[hand]
            if start > times[-1] + 1e-3:
                sag = float(np.clip((start - times[-1] - 1.2) / 4.0, 0.0, 0.3))
                times.append(start)
                poses.append(poses[-1] + (ready - poses[-1]) * sag)
            if end > times[-1] + 1e-3:
                times.append(end)
                poses.append(REST if target == "rest" else ready)
    if times[-1] < duration:
        times.append(duration + 1.0)
        poses.append(poses[-1] + (ready - poses[-1]) * 0.3)
    return np.array(times), _limit_speed(np.array(times), np.array(poses), lerp(120.0, 200.0, style.stroke_speed))


def _limit_speed(times: np.ndarray, poses: np.ndarray, speed: float) -> np.ndarray:
    """Poses (K, 6) shortened so no key-to-key move is faster on average than `speed` cm/s (or 6 rad/s for the
    angles): fast strokes keep their timing and lose amplitude, as a hurried arm does."""
    out = poses.copy()
    limit = np.array([speed] * 3 + [6.0] * 3)
    for k in range(1, len(out)):
        step = poses[k] - out[k - 1]
        dt = times[k] - times[k - 1]
        scale = min(1.0, float(np.min(limit * dt / np.maximum(np.abs(step), 1e-9))))
        if np.linalg.norm(step[:3]) > speed * dt:
            scale = min(scale, speed * dt / float(np.linalg.norm(step[:3])))
        out[k] = out[k - 1] + step * scale
    return out
