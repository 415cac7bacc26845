"""Trunk, head and legs of the procedural motion: posture, breathing, lean and sway with emphasis, weight shifts on
soft knees, head nods and turns on prominences with slow drift; feet stay planted (leg IK)."""

from __future__ import annotations

import numpy as np

from gesturecast.model.geometry.humanoid import ROTATION_ORDER
from gesturecast.model.geometry.rotations import euler_to_quat, quat_from_matrix, quat_inv, quat_mul
from gesturecast.model.geometry.skeleton import Skeleton, forward_kinematics
from gesturecast.model.synth.curves import lerp, minimum_jerk, smooth_noise, stances, weighted_pulses
from gesturecast.model.synth.ik import two_bone_ik
from gesturecast.model.synth.style import Style

_HIPS_HEIGHT = 94.0
_LEG_REACH = 0.998
_LEG_POLE = np.array([0.15, 0.0, 1.0])


def _euler(z: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Quaternions (T, 4) from ZXY Euler angles in degrees."""
    return euler_to_quat(np.radians(np.stack([z, x, y], axis=-1)), ROTATION_ORDER)


def _head_turns(style: Style, prominences: np.ndarray, rng: np.random.Generator, t: np.ndarray) -> np.ndarray:
    """Head yaw (T,) in degrees: turns to new directions at some prominences, held between them."""
    amp = lerp(3.0, 22.0, style.head)
    chosen = prominences[rng.random(len(prominences)) < lerp(0.1, 0.5, style.head)] if len(prominences) else []
    keys_t, keys_v = [0.0], [rng.normal(0.0, 0.3 * amp)]
    for time, strength in chosen:
        if time - keys_t[-1] > 0.6:
            keys_t += [time - 0.35, time]
            keys_v += [keys_v[-1], float(np.clip(rng.normal(0.0, amp), -1.6 * amp, 1.6 * amp)) * (0.6 + 0.4 * strength)]
    return minimum_jerk(np.array(keys_t), np.array(keys_v)[:, None], t)[:, 0]


def body_pose(
    style: Style, prominences: np.ndarray, rng: np.random.Generator, t: np.ndarray, duration: float, skeleton: Skeleton
) -> tuple[np.ndarray, np.ndarray]:
    """Local rotations (T, J, 4) and translations (T, J, 3) of hips, spine, neck and head (arms and legs at rest)."""
    count, joints = len(t), skeleton.num_joints
    rotations = np.zeros((count, joints, 4))
    rotations[..., 0] = 1.0
    positions = np.broadcast_to(skeleton.offsets, (count, joints, 3)).copy()
    times = prominences[:, 0] if len(prominences) else np.zeros(0)
    weights = prominences[:, 1] if len(prominences) else np.zeros(0)
    energy = lerp(0.5, 1.4, 0.5 * (style.extent + style.head))
    emphasis = weighted_pulses(times, weights, t, 0.25, 0.6)
    lean = (
        lerp(-4.0, 16.0, style.posture)
        + 4.5 * energy * smooth_noise(rng, t, 1, 0.04, 0.25)[:, 0]
        + 5.0 * energy * np.tanh(emphasis)
    )
    side = 1.6 * energy * smooth_noise(rng, t, 1, 0.05, 0.3)[:, 0]
    twist = 3.0 * energy * smooth_noise(rng, t, 1, 0.05, 0.35)[:, 0]
    breath = np.sin(2.0 * np.pi * t / rng.uniform(3.5, 4.8) + rng.uniform(0.0, 2.0 * np.pi))
    shift = stances(rng, t, duration, 3.0, (4.0, 10.0), 1.4) + 0.5 * smooth_noise(rng, t, 1, 0.05, 0.2)[:, 0]
    index = skeleton.index
    dip = 0.8 * np.abs(np.gradient(shift, t)) + 0.4 * np.abs(smooth_noise(rng, t, 1, 0.03, 0.1)[:, 0])
    positions[:, index("Hips")] = np.stack(
        [shift, _HIPS_HEIGHT + 0.15 * breath - dip, -0.12 * lean + 0.6 * smooth_noise(rng, t, 1, 0.05, 0.3)[:, 0]],
        axis=-1,
    )
    rotations[:, index("Hips")] = _euler(0.8 * shift, 0.25 * lean, 0.5 * twist)
    for name, share in (("Spine", 0.35), ("Chest", 0.35), ("UpperChest", 0.3)):
        rotations[:, index(name)] = _euler(
            (-0.8 * shift + side) * share, (0.75 * lean - 0.8 * breath) * share, twist * share
        )
    drift = lerp(1.0, 5.0, style.head) * smooth_noise(rng, t, 3, 0.08, 0.4)
    jitter = lerp(0.6, 3.0, style.head) * smooth_noise(rng, t, 3, 0.8, 2.5)
    strong = prominences[prominences[:, 1] > 0.3] if len(prominences) else prominences
    chosen = strong[rng.random(len(strong)) < lerp(0.1, 0.9, style.head)] if len(strong) else strong
    nods = (
        weighted_pulses(chosen[:, 0], lerp(5.0, 15.0, style.head) * chosen[:, 1], t, 0.18, 0.3)
        if len(chosen)
        else 0 * t
    )
    yaw = _head_turns(style, prominences, rng, t)
    tilt = drift[:, 2] + jitter[:, 2]
    pitch = drift[:, 1] + jitter[:, 1] + nods - 0.5 * lean
    rotations[:, index("Neck")] = _euler(0.4 * tilt, 0.4 * pitch, 0.4 * (yaw + drift[:, 0]) - 0.4 * twist)
    rotations[:, index("Head")] = _euler(0.6 * tilt, 0.6 * pitch, 0.6 * (yaw + drift[:, 0] + jitter[:, 0]))
    return rotations, positions


def solve_legs(rotations: np.ndarray, world_rot: np.ndarray, world_pos: np.ndarray, skeleton: Skeleton) -> None:
    """Keep both feet planted at their rest positions: leg IK from the hips, knees forward, feet flat (in place)."""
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
