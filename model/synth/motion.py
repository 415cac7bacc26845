"""Rule-based co-speech motion for the procedural corpus, timed to prominences found in the audio.

Prominences (onset-strength peaks weighted by loudness) are grouped per phrase into gesture units; each gesture
has preparation, a stroke that lands on a prominence, a hold, and (in pauses) a retraction to rest. Hand targets
are keyframed in a chest-centred, hips-facing frame, interpolated with minimum-jerk easing, and turned into arm
rotations by analytic two-bone IK. Breathing, posture, weight shift, sway and head nods complete the body.
The style vector shapes all of it (see `gesturecast.model.synth.style`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import librosa
import numpy as np

from gesturecast.model.geometry.humanoid import ROTATION_ORDER, humanoid_skeleton
from gesturecast.model.geometry.rotations import (
    euler_to_quat,
    quat_apply,
    quat_from_axis_angle,
    quat_from_matrix,
    quat_inv,
    quat_mul,
    quat_normalize,
)
from gesturecast.model.geometry.skeleton import Motion, Skeleton, forward_kinematics
from gesturecast.model.synth.style import Style

FPS = 30.0
KINDS = ("beat", "presentation", "point", "container", "shrug")
#: Stroke duration of each kind relative to the style's base (larger movements take longer).
_STROKE_SCALE = {"beat": 0.7, "presentation": 1.2, "point": 1.3, "container": 1.0, "shrug": 1.2}
_HOP_S = 0.01
_MAX_HOLD_GAP = 1.4
_MIN_PREP = 0.18
_MIN_REST_PREP = 0.25
_REACH = 0.985
_LEG_REACH = 0.998
_HIPS_HEIGHT = 94.0
_POLE = np.array([0.5, -1.0, -0.35])
_LEG_POLE = np.array([0.15, 0.0, 1.0])
# Pose vector of one hand: target x, y, z (cm, chest frame), supination, wrist extension, shoulder raise (rad).
_REST = np.array([21.0, -37.0, 4.0, 0.0, 0.05, 0.0])


@dataclass
class GestureEvent:
    """One gesture: its kind, which hands, and its phase times in seconds (retract_end None: no retraction)."""

    kind: str
    hands: str
    prep_start: float
    stroke_start: float
    stroke_end: float
    hold_end: float
    retract_end: float | None
    strength: float

    def as_dict(self) -> dict[str, object]:
        """JSON-ready fields, times rounded to the millisecond."""
        return {k: (round(float(v), 3) if isinstance(v, float) else v) for k, v in asdict(self).items()}


def _lerp(a: float, b: float, t: float) -> float:
    """a + (b - a) t."""
    return a + (b - a) * t


def detect_prominences(audio: np.ndarray, sr: int) -> np.ndarray:
    """Acoustic prominences (N, 2): time (s) and strength in [0, 1] of onset-strength peaks in voiced audio."""
    hop = int(round(_HOP_S * sr))
    audio = np.asarray(audio, dtype=np.float32)
    envelope = librosa.onset.onset_strength(y=audio, sr=sr, hop_length=hop)
    frames = librosa.onset.onset_detect(onset_envelope=envelope, sr=sr, hop_length=hop, units="frames")
    rms = librosa.feature.rms(y=audio, frame_length=4 * hop, hop_length=hop)[0]
    frames = frames[frames < len(rms)]
    level = rms[frames]
    voiced = level > 0.05 * rms.max(initial=1e-9)
    frames, level = frames[voiced], level[voiced]
    if len(frames) == 0:
        return np.zeros((0, 2))
    raw = envelope[frames] * np.sqrt(level)
    strength = raw / raw.max()
    return np.stack([librosa.frames_to_time(frames, sr=sr, hop_length=hop), strength], axis=1)


def _choose_kind(rng: np.random.Generator, two_handed: bool, in_unit: bool) -> str:
    """Gesture kind: mostly beats inside a unit; presentation/point (one hand) or container (two hands) to open."""
    if in_unit and rng.random() < 0.6:
        return "beat"
    kinds, weights = (
        (("beat", "presentation", "container"), (0.4, 0.3, 0.3))
        if two_handed
        else (("beat", "presentation", "point"), (0.45, 0.35, 0.2))
    )
    return kinds[int(rng.choice(len(kinds), p=weights))]


def _choose_hands(rng: np.random.Generator, style: Style, previous: str | None) -> str:
    """'both' with a probability set by symmetry, else the hand chosen by handedness; often repeats in a unit."""
    if previous is not None and rng.random() < 0.5:
        return previous
    if rng.random() < _lerp(0.03, 0.9, style.symmetry):
        return "both"
    return "right" if rng.random() < style.handedness else "left"


def plan_gestures(
    prominences: np.ndarray,
    phrases: list[tuple[float, float]],
    style: Style,
    rng: np.random.Generator,
    duration: float,
) -> list[GestureEvent]:
    """Place non-overlapping gestures on prominences phrase by phrase; retract in pauses and before long gaps."""
    events: list[GestureEvent] = []
    busy = 0.0
    unit: list[GestureEvent] = []
    stroke_base = _lerp(0.4, 0.16, style.stroke_speed)
    retract_base = _lerp(0.75, 0.4, style.stroke_speed)
    min_gap = _lerp(0.9, 0.3, style.rate)

    last_use: dict[str, float] = {}

    def close_unit(at: float, limit: float) -> None:
        nonlocal busy, unit
        if unit:
            last = unit[-1]
            start = max(last.hold_end, at)
            last.retract_end = min(start + retract_base * rng.uniform(0.85, 1.2), max(limit, start + 0.25))
            busy = last.retract_end
        unit = []
        last_use.clear()

    for index, (p0, p1) in enumerate(phrases):
        following = phrases[index + 1][0] if index + 1 < len(phrases) else duration
        inside = (
            prominences[(prominences[:, 0] >= p0) & (prominences[:, 0] <= p1 + 0.05)]
            if len(prominences)
            else prominences
        )
        shrug_at = len(inside) - 1 if len(inside) and rng.random() < 0.2 else -1
        for k, (t, strength) in enumerate(inside):
            if unit and t - unit[-1].hold_end > _MAX_HOLD_GAP:
                close_unit(unit[-1].hold_end, t - 0.5)
            shrug = k == shrug_at
            if not shrug and rng.random() > _lerp(0.12, 0.95, style.rate) * (0.55 + 0.45 * strength):
                continue
            if events and t - events[-1].stroke_end < min_gap:
                continue
            hands = "both" if shrug else _choose_hands(rng, style, unit[-1].hands if unit else None)
            kind = "shrug" if shrug else _choose_kind(rng, hands == "both", bool(unit))
            stroke = stroke_base * rng.uniform(0.85, 1.15) * _STROKE_SCALE[kind]
            stroke_start = t - stroke
            prep = _lerp(0.25, 0.15, style.stroke_speed) * rng.uniform(0.8, 1.2)
            involved = ("left", "right") if hands == "both" else (hands,)
            from_rest = any(h not in last_use or stroke_start - prep - last_use[h] > _MAX_HOLD_GAP for h in involved)
            if from_rest:
                prep = _lerp(0.5, 0.25, style.stroke_speed) * rng.uniform(0.8, 1.2)
            prep_start = max(stroke_start - prep, busy + 0.02)
            if stroke_start - prep_start < (_MIN_REST_PREP if from_rest else _MIN_PREP):
                continue
            hold = rng.uniform(0.04, 0.12) if kind == "beat" else rng.uniform(0.15, 0.4) * (1.5 if shrug else 1.0)
            event = GestureEvent(
                kind, hands, prep_start, stroke_start, float(t), float(t) + hold, None, float(strength)
            )
            events.append(event)
            unit.append(event)
            last_use.update({h: event.hold_end for h in involved})
            busy = event.hold_end
        if following - p1 >= 0.45 or index + 1 == len(phrases):
            close_unit(p1, following - 0.05)
    return events


def _gesture_poses(kind: str, side: float, style: Style, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Preparation and stroke pose vectors for one hand (side +1 left, -1 right) of a gesture kind."""
    amp = _lerp(0.5, 1.5, style.extent)
    cy = _lerp(-30.0, 4.0, style.height) + rng.normal(0.0, 2.0)
    cz = 22.0 + 8.0 * style.extent + rng.normal(0.0, 2.0)
    if kind == "beat":
        stroke = np.array([14.0 + 8.0 * amp, cy, cz, 0.5, -0.15, 0.0])
        prep = stroke + np.array([0.0, 4.0 + 6.0 * amp, -1.0, 0.0, 0.35, 0.0])
    elif kind == "presentation":
        stroke = np.array([18.0 + 14.0 * amp, cy + 4.0, cz + 6.0 * amp, 1.4, 0.25, 0.0])
        prep = np.array([10.0, cy - 2.0, cz - 4.0, 0.4, 0.0, 0.0])
    elif kind == "point":
        stroke = np.array([20.0 + 14.0 * amp, cy + 10.0, cz + 14.0 * amp, 0.1, 0.0, 0.0])
        prep = np.array([12.0, cy, cz - 4.0, 0.2, 0.1, 0.0])
    elif kind == "container":
        stroke = np.array([9.0 + 6.0 * amp, cy + 2.0, cz + 4.0, 0.2, 0.1, 0.0])
        prep = np.array([14.0 + 8.0 * amp, cy + 7.0, cz + 2.0, 0.2, 0.2, 0.0])
    else:
        stroke = np.array([22.0 + 8.0 * amp, cy - 8.0, cz - 2.0, 1.5, 0.3, 0.22 + 0.1 * amp])
        prep = np.array([15.0, cy - 10.0, cz - 6.0, 0.6, 0.1, 0.0])
    jitter = np.concatenate([rng.normal(0.0, 2.5 * amp, 3), rng.normal(0.0, 0.1, 3) * [1, 1, 0]])
    mirror = np.array([side, 1.0, 1.0, 1.0, 1.0, 1.0])
    return (prep + jitter) * mirror, (stroke + jitter) * mirror


def _hand_keys(
    events: list[GestureEvent], hand: str, style: Style, rng: np.random.Generator, duration: float
) -> tuple[np.ndarray, np.ndarray]:
    """Keyframe times (K,) and pose vectors (K, 6) of one hand over the take."""
    side = 1.0 if hand == "left" else -1.0
    rest = _REST * np.array([side, 1, 1, 1, 1, 1])
    retract = _lerp(0.75, 0.4, style.stroke_speed)
    times, poses = [0.0], [rest]
    up = False
    for event in events:
        if event.hands in (hand, "both"):
            if up and event.prep_start - times[-1] > _MAX_HOLD_GAP and times[-1] + retract < event.prep_start - 0.1:
                times.append(times[-1] + retract)
                poses.append(rest)
            prep, stroke = _gesture_poses(event.kind, side, style, rng)
            hold = stroke + np.array([0.0, -1.0, -1.0, 0.0, 0.0, 0.0]) * rng.uniform(0.5, 1.5)
            for t, pose in (
                (event.prep_start, poses[-1]),
                (event.stroke_start, prep),
                (event.stroke_end, stroke),
                (event.hold_end, hold),
            ):
                if t > times[-1] + 1e-3:
                    times.append(t)
                    poses.append(pose)
            up = True
        if event.retract_end is not None and up and event.retract_end > times[-1] + 1e-3:
            times.append(event.retract_end)
            poses.append(rest)
            up = False
    if up:
        times.append(min(times[-1] + retract, max(duration, times[-1] + 0.2)))
        poses.append(rest)
    return np.array(times), np.array(poses)


def minimum_jerk(times: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Interpolate keyframes (K,), (K, D) at times t with minimum-jerk easing (zero velocity at each key)."""
    if len(times) == 1:
        return np.broadcast_to(values[0], (len(t), values.shape[1])).copy()
    i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    tau = np.clip((t - times[i]) / (times[i + 1] - times[i]), 0.0, 1.0)
    s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
    return values[i] + (values[i + 1] - values[i]) * s[:, None]


def smooth_noise(
    rng: np.random.Generator, t: np.ndarray, dims: int, low: float, high: float, terms: int = 5
) -> np.ndarray:
    """Band-limited noise (T, dims) of unit RMS: random sinusoids with frequencies in [low, high] Hz."""
    freq = rng.uniform(low, high, (terms, dims))
    phase = rng.uniform(0.0, 2.0 * np.pi, (terms, dims))
    return np.sin(2.0 * np.pi * freq[None] * t[:, None, None] + phase[None]).sum(axis=1) / np.sqrt(terms / 2.0)


def _frame(a: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Rotation matrices (T, 3, 3) with columns a, h, a × h (a, h orthonormal)."""
    return np.stack([a, h, np.cross(a, h)], axis=-1)


def _unit(v: np.ndarray) -> np.ndarray:
    """Normalise the last axis."""
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)


def two_bone_ik(
    root: np.ndarray,
    target: np.ndarray,
    lengths: tuple[float, float],
    pole: np.ndarray,
    rest_dir: np.ndarray,
    rest_hinge: np.ndarray,
    reach: float = _REACH,
) -> tuple[np.ndarray, np.ndarray]:
    """World rotation matrices (T, 3, 3) of the upper and lower bone reaching from root toward target.

    The middle joint bends toward `pole` (T, 3); the bones' rest direction and hinge axis define the rest frame,
    so the lower bone's local rotation is a pure hinge. Targets are pulled within `reach` of full extension.
    """
    l1, l2 = lengths
    offset = target - root
    distance = np.clip(np.linalg.norm(offset, axis=-1), 0.3 * (l1 + l2), reach * (l1 + l2))
    u = _unit(offset)
    v = _unit(pole - np.sum(pole * u, axis=-1, keepdims=True) * u)
    cos_a = np.clip((l1**2 + distance**2 - l2**2) / (2.0 * l1 * distance), -1.0, 1.0)
    elbow = root + l1 * (cos_a[:, None] * u + np.sqrt(1.0 - cos_a**2)[:, None] * v)
    hand = root + distance[:, None] * u
    hinge = _unit(np.cross(v, u))
    rest = _frame(np.broadcast_to(rest_dir, u.shape), np.broadcast_to(rest_hinge, u.shape))
    upper = _frame(_unit(elbow - root), hinge) @ np.swapaxes(rest, -1, -2)
    lower = _frame(_unit(hand - elbow), hinge) @ np.swapaxes(rest, -1, -2)
    return upper, lower


def _events_pulse(times: np.ndarray, t: np.ndarray, before: float, after: float) -> np.ndarray:
    """Sum of raised-cosine bumps (T, N) peaking at each time, rising over `before`, falling over `after`."""
    d = t[:, None] - times[None, :]
    rise = 0.5 * (1.0 + np.cos(np.pi * np.clip(-d / before, 0.0, 1.0)))
    fall = 0.5 * (1.0 + np.cos(np.pi * np.clip(d / after, 0.0, 1.0)))
    return np.where(d < 0, rise, fall)


def _weight_shift(rng: np.random.Generator, t: np.ndarray, duration: float) -> np.ndarray:
    """Lateral hips shift (T,) in cm: occasional smooth steps between stances plus slow sway."""
    keys_t, keys_v = [0.0], [rng.uniform(-2.0, 2.0)]
    while keys_t[-1] < duration:
        start = keys_t[-1] + rng.uniform(5.0, 12.0)
        keys_t += [start, start + rng.uniform(1.0, 2.0)]
        keys_v += [keys_v[-1], rng.uniform(-2.5, 2.5)]
    return (
        minimum_jerk(np.array(keys_t), np.array(keys_v)[:, None], t)[:, 0]
        + 0.4 * smooth_noise(rng, t, 1, 0.05, 0.2)[:, 0]
    )


def _euler(z: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Quaternions (T, 4) from ZXY Euler angles in degrees."""
    return euler_to_quat(np.radians(np.stack([z, x, y], axis=-1)), ROTATION_ORDER)


def _body(
    style: Style, prominences: np.ndarray, rng: np.random.Generator, t: np.ndarray, duration: float, skeleton: Skeleton
) -> tuple[np.ndarray, np.ndarray]:
    """Local rotations (T, J, 4) and translations (T, J, 3) of torso, head, shoulders at rest, legs to come."""
    count, joints = len(t), skeleton.num_joints
    rotations = np.zeros((count, joints, 4))
    rotations[..., 0] = 1.0
    positions = np.broadcast_to(skeleton.offsets, (count, joints, 3)).copy()
    lean = _lerp(-4.0, 16.0, style.posture) + 1.0 * smooth_noise(rng, t, 1, 0.03, 0.15)[:, 0]
    breath = np.sin(2.0 * np.pi * t / rng.uniform(3.5, 4.8) + rng.uniform(0.0, 2.0 * np.pi))
    sway = smooth_noise(rng, t, 3, 0.05, 0.3)
    shift = _weight_shift(rng, t, duration)
    index = skeleton.index
    positions[:, index("Hips")] = np.stack(
        [shift, _HIPS_HEIGHT + 0.2 * breath, -0.15 * lean + 0.5 * sway[:, 2]], axis=-1
    )
    rotations[:, index("Hips")] = _euler(0.6 * shift, 0.0 * t, 1.5 * sway[:, 0])
    for name, share in (("Spine", 0.4), ("Chest", 0.35), ("UpperChest", 0.25)):
        rotations[:, index(name)] = _euler(
            -0.4 * shift * share + 0.6 * sway[:, 1] * share,
            lean * share - 0.8 * breath * share,
            -1.2 * sway[:, 0] * share,
        )
    head_amp = _lerp(0.5, 5.0, style.head)
    drift = head_amp * smooth_noise(rng, t, 3, 0.08, 0.4) + _lerp(0.0, 2.0, style.head) * smooth_noise(
        rng, t, 3, 0.5, 1.2
    )
    strong = prominences[prominences[:, 1] > 0.35] if len(prominences) else prominences
    chosen = strong[rng.random(len(strong)) < _lerp(0.05, 0.85, style.head)] if len(strong) else strong
    nods = (
        (_events_pulse(chosen[:, 0], t, 0.2, 0.3) * (_lerp(2.0, 11.0, style.head) * chosen[:, 1])[None]).sum(axis=1)
        if len(chosen)
        else 0.0 * t
    )
    rotations[:, index("Neck")] = _euler(0.4 * drift[:, 2], -0.45 * lean + 0.4 * drift[:, 1], 0.4 * drift[:, 0])
    rotations[:, index("Head")] = _euler(0.6 * drift[:, 2], 0.6 * drift[:, 1] + nods, 0.6 * drift[:, 0])
    return rotations, positions


def _solve_legs(rotations: np.ndarray, world_rot: np.ndarray, world_pos: np.ndarray, skeleton: Skeleton) -> None:
    """Keep both feet planted at their rest positions: leg IK from the hips, feet flat (in place)."""
    index = skeleton.index
    rest_rot, rest_pos = forward_kinematics(
        np.tile([1.0, 0.0, 0.0, 0.0], (skeleton.num_joints, 1)), skeleton.offsets, skeleton.parents
    )
    hips_inv = quat_inv(world_rot[:, index("Hips")])
    for side in ("Left", "Right"):
        upper_j, lower_j, foot_j = index(side + "UpperLeg"), index(side + "LowerLeg"), index(side + "Foot")
        foot = rest_pos[foot_j]
        lengths = (float(np.linalg.norm(skeleton.offsets[lower_j])), float(np.linalg.norm(skeleton.offsets[foot_j])))
        pole = np.broadcast_to(
            _LEG_POLE * np.array([1.0 if side == "Left" else -1.0, 1.0, 1.0]), world_pos[:, upper_j].shape
        )
        upper, lower = two_bone_ik(
            world_pos[:, upper_j],
            np.broadcast_to(foot, world_pos[:, upper_j].shape),
            lengths,
            pole,
            np.array([0.0, -1.0, 0.0]),
            np.array([1.0, 0.0, 0.0]),
            _LEG_REACH,
        )
        upper_q, lower_q = quat_from_matrix(upper), quat_from_matrix(lower)
        rotations[:, upper_j] = quat_mul(hips_inv, upper_q)
        rotations[:, lower_j] = quat_mul(quat_inv(upper_q), lower_q)
        rotations[:, foot_j] = quat_inv(lower_q)


def _chest_targets(pose: np.ndarray, chest_pos: np.ndarray, facing: np.ndarray) -> np.ndarray:
    """World hand targets from chest-frame pose positions, pushed in front of the torso near the midline."""
    x, y, z = pose[:, 0], pose[:, 1], pose[:, 2]
    front = 16.0 * np.clip(1.0 - (np.abs(x) / 24.0) ** 2, 0.0, 1.0) * (y > -48.0)
    z = front + np.logaddexp(0.0, (z - front) / 2.0) * 2.0
    return chest_pos + quat_apply(facing, np.stack([x, y, z], axis=-1))


def _solve_arm(
    side: str, pose: np.ndarray, rotations: np.ndarray, world_rot: np.ndarray, world_pos: np.ndarray, skeleton: Skeleton
) -> None:
    """Arm rotations of one side (in place) reaching the hand track, with forearm twist and wrist extension."""
    index = skeleton.index
    sign = 1.0 if side == "Left" else -1.0
    shoulder_j, upper_j, lower_j, hand_j = (index(side + n) for n in ("Shoulder", "UpperArm", "LowerArm", "Hand"))
    raise_q = quat_from_axis_angle(np.array([0.0, 0.0, sign]), pose[:, 5])
    rotations[:, shoulder_j] = raise_q
    shoulder_world = quat_mul(world_rot[:, index("UpperChest")], raise_q)
    root = world_pos[:, index("UpperChest")] + quat_apply(
        world_rot[:, index("UpperChest")], skeleton.offsets[shoulder_j]
    )
    root = root + quat_apply(shoulder_world, skeleton.offsets[upper_j])
    hips_yaw = world_rot[:, index("Hips")] * np.array([1.0, 0.0, 1.0, 0.0])
    facing = quat_normalize(hips_yaw)
    target = _chest_targets(pose, world_pos[:, index("UpperChest")], facing)
    pole = quat_apply(facing, _POLE * np.array([sign, 1.0, 1.0]))
    lengths = (float(np.linalg.norm(skeleton.offsets[lower_j])), float(np.linalg.norm(skeleton.offsets[hand_j])))
    upper, lower = two_bone_ik(root, target, lengths, pole, np.array([sign, 0.0, 0.0]), np.array([0.0, -sign, 0.0]))
    upper_q, lower_q = quat_from_matrix(upper), quat_from_matrix(lower)
    forearm = quat_apply(lower_q, np.array([sign, 0.0, 0.0]))
    lower_q = quat_mul(quat_from_axis_angle(forearm, -sign * pose[:, 3]), lower_q)
    rotations[:, upper_j] = quat_mul(quat_inv(shoulder_world), upper_q)
    rotations[:, lower_j] = quat_mul(quat_inv(upper_q), lower_q)
    rotations[:, hand_j] = quat_from_axis_angle(np.array([0.0, 0.0, sign]), sign * pose[:, 4])


def render_motion(
    events: list[GestureEvent],
    prominences: np.ndarray,
    style: Style,
    duration: float,
    rng: np.random.Generator,
    skeleton: Skeleton | None = None,
) -> Motion:
    """The take's motion at 30 fps on the humanoid: body, nods, and both arms following their gesture tracks."""
    skeleton = skeleton or humanoid_skeleton()
    t = np.arange(int(round(duration * FPS))) / FPS
    rotations, positions = _body(style, prominences, rng, t, duration, skeleton)
    world_rot, world_pos = forward_kinematics(rotations, positions, skeleton.parents)
    _solve_legs(rotations, world_rot, world_pos, skeleton)
    amp = _lerp(0.5, 1.5, style.extent)
    for side in ("Left", "Right"):
        times, poses = _hand_keys(events, side.lower(), style, rng, duration)
        track = minimum_jerk(times, poses, t)
        track[:, :3] += smooth_noise(rng, t, 3, 0.15, 0.7) * 0.8 * amp
        _solve_arm(side, track, rotations, world_rot, world_pos, skeleton)
    return Motion(skeleton, quat_normalize(rotations), positions, FPS)


def synthesize_motion(
    audio: np.ndarray,
    sr: int,
    phrases: list[tuple[float, float]],
    style: Style,
    rng: np.random.Generator,
) -> tuple[Motion, list[GestureEvent], np.ndarray]:
    """Motion for a take's audio: prominences from the audio, gestures planned per phrase, then rendered."""
    duration = len(audio) / sr
    prominences = detect_prominences(audio, sr)
    events = plan_gestures(prominences, phrases, style, rng, duration)
    return render_motion(events, prominences, style, duration, rng), events, prominences
