"""Rule-based co-speech motion for the procedural corpus, timed to prominences found in the audio.

Prominences (onset-strength peaks weighted by loudness) get gestures planned hand by hand
(`gesturecast.model.synth.gesture_plan`); each hand's keyframed targets, in a chest-centred, hips-facing frame, are
interpolated with minimum-jerk easing and turned into arm rotations by analytic two-bone IK. Trunk, head and legs
come from `gesturecast.model.synth.body`. The style vector shapes all of it (see `gesturecast.model.synth.style`).
"""

from __future__ import annotations

import librosa
import numpy as np

from gesturecast.model.geometry.humanoid import humanoid_skeleton
from gesturecast.model.geometry.rotations import (
    quat_apply,
    quat_from_axis_angle,
    quat_from_matrix,
    quat_inv,
    quat_mul,
    quat_normalize,
)
from gesturecast.model.geometry.skeleton import Motion, Skeleton, forward_kinematics
from gesturecast.model.synth.body import body_pose, solve_legs
from gesturecast.model.synth.curves import lerp, minimum_jerk, smooth_noise, weighted_pulses
from gesturecast.model.synth.gesture_plan import KINDS, GestureEvent, hand_keys, plan_gestures
from gesturecast.model.synth.ik import two_bone_ik
from gesturecast.model.synth.style import Style

__all__ = ["FPS", "KINDS", "GestureEvent", "detect_prominences", "plan_gestures", "render_motion", "synthesize_motion"]

FPS = 30.0
_HOP_S = 0.01
#: Elbows bend out, down and back: never along a reach, from hanging arms to raised ones.
_POLE = np.array([0.45, -0.65, -0.6])
#: Share of the arm's reach past which a target is approached smoothly.
_SOFT_REACH = 0.85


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
    upper, lower = two_bone_ik(
        root, target, lengths, pole, np.array([sign, 0.0, 0.0]), np.array([0.0, -sign, 0.0]), soft=_SOFT_REACH
    )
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
    """The take's motion at 30 fps on the humanoid: body, head, and both arms following their own gesture tracks."""
    skeleton = skeleton or humanoid_skeleton()
    t = np.arange(int(round(duration * FPS))) / FPS
    rotations, positions = body_pose(style, prominences, rng, t, duration, skeleton)
    world_rot, world_pos = forward_kinematics(rotations, positions, skeleton.parents)
    solve_legs(rotations, world_rot, world_pos, skeleton)
    amp = lerp(0.5, 1.5, style.extent)
    times = prominences[:, 0] if len(prominences) else np.zeros(0)
    activity = 0.2 + 0.8 * np.clip(weighted_pulses(times, np.ones(len(times)), t, 0.8, 1.0), 0.0, 1.0)
    for side in ("Left", "Right"):
        keys, poses = hand_keys(events, side.lower(), style, rng, duration)
        track = minimum_jerk(keys, poses, t) * np.array([1.0 if side == "Left" else -1.0, 1, 1, 1, 1, 1])
        track[:, :3] += smooth_noise(rng, t, 3, 0.15, 0.9) * (1.2 * amp * activity)[:, None]
        track[:, 1] += smooth_noise(rng, t, 1, 0.03, 0.12)[:, 0] * 3.0 * amp * activity  # each hand's home height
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
