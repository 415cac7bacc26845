"""Human-likeness statistics of a take: how far, how high, how independently and how repetitively the hands move,
how much head and trunk move, and whether hands drop in short pauses, computed the same way for real mocap and for
generated motion so the two can be compared on the same speech (docs/evaluation.md, "Judged against real mocap").

Everything is computed from world joint transforms at 30 fps, skipping the first seconds (motion starts from the
rest pose). Joints are found by role, so the ZEGGS skeleton and the procedural humanoid are read alike.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.features.transcripts import speech_segments_from_energy
from gesturecast.model.geometry.rotations import quat_inv, quat_mul
from gesturecast.model.geometry.skeleton import Motion, Skeleton, resample

FPS = 30.0
#: Seconds skipped at the start of a take (the stream starts from the rest pose).
SKIP_S = 2.0
#: The short pauses whose hand drops are counted, in seconds.
SHORT_PAUSE = (0.3, 2.0)
#: A hand is "back at rest" within this many centimetres of its 2nd-percentile height above the hips.
REST_MARGIN_CM = 4.0
#: Seconds after a pause in which a drop still counts.
PAUSE_TAIL_S = 0.3
#: The energy pause detector: frames this many dB below the take's loud level are silent; speech padded by the margin.
PAUSE_THRESHOLD_DB, PAUSE_MARGIN_S = -30.0, 0.05
#: Near-copy windows: length and stride in frames, the least gap between compared windows, the velocity r.
WINDOW, STRIDE, MIN_GAP, COPY_R = 60, 15, 60, 0.8

#: The statistics, in table order: key -> label with unit.
STATISTICS = {
    "wrist_speed": "mean wrist speed (cm/s, body frame)",
    "wrist_height": "median wrist height above hips (cm)",
    "above_mid": "time with a wrist above the hip-shoulder midpoint (%)",
    "wrist_sideways_std": "wrist sideways (x) std in the body frame (cm)",
    "beyond_shoulder_p95": "wrist out beyond the shoulder, p95 (cm)",
    "lr_height_corr": "left/right correlation of wrist height",
    "head_speed": "head angular speed relative to the chest (deg/s)",
    "trunk_lean_std": "trunk lean std (deg)",
    "near_copy": "2-s windows with a near-copy in the take (%)",
    "pause_drops": "hands back to rest in short pauses (share)",
}

_ROLE_NAMES = {
    "hips": ("Hips",),
    "chest": ("Spine3", "UpperChest", "Spine2", "Chest"),
    "neck": ("Neck",),
    "head": ("Head",),
    "shoulder": ("{s}Arm", "{s}UpperArm"),
    "wrist": ("{s}Hand",),
    "hip": ("{s}UpLeg", "{s}UpperLeg"),
}


@dataclass(frozen=True)
class BodyRoles:
    """Joint indices by role on one skeleton; left and right pairs as (left, right)."""

    hips: int
    chest: int
    neck: int
    head: int
    shoulders: tuple[int, int]
    wrists: tuple[int, int]
    hip_joints: tuple[int, int]

    @classmethod
    def of(cls, skeleton: Skeleton) -> BodyRoles:
        """Find each role by its ZEGGS or humanoid name (Mixamo's `mixamorig:` prefix is ignored)."""
        names = {name.split(":")[-1]: index for index, name in enumerate(skeleton.names)}

        def find(role: str, side: str = "") -> int:
            for pattern in _ROLE_NAMES[role]:
                name = pattern.format(s=side)
                if name in names:
                    return names[name]
            raise GesturecastError(
                f"the skeleton has no {side.lower()}{' ' if side else ''}{role} joint "
                f"(looked for {', '.join(p.format(s=side) for p in _ROLE_NAMES[role])})"
            )

        pair = lambda role: (find(role, "Left"), find(role, "Right"))  # noqa: E731
        return cls(
            find("hips"), find("chest"), find("neck"), find("head"), pair("shoulder"), pair("wrist"), pair("hip")
        )


@dataclass(frozen=True)
class BodyTrack:
    """World joint positions and rotations of one take at 30 fps, and its body frame per frame."""

    positions: np.ndarray  # (T, J, 3) in centimetres
    rotations: np.ndarray  # (T, J, 4)
    body_axes: np.ndarray  # (T, 3, 3): rows x (left), y (up), z (forward)
    roles: BodyRoles
    start: float  # seconds of the original take at frame 0

    def in_body(self, joint: int) -> np.ndarray:
        """Positions (T, 3) of a joint in the body frame: origin at the hips, axes `body_axes`."""
        rel = self.positions[:, joint] - self.positions[:, self.roles.hips]
        return np.einsum("tij,tj->ti", self.body_axes, rel)


def body_track(motion: Motion, centimetres_per_unit: float = 1.0, skip_s: float = SKIP_S) -> BodyTrack:
    """The take resampled to 30 fps, its first `skip_s` seconds dropped, positions in centimetres."""
    if motion.fps != FPS:
        motion = resample(motion, FPS)
    skip = int(round(skip_s * FPS))
    if motion.num_frames - skip < WINDOW + MIN_GAP + 2:
        raise GesturecastError(
            f"human-likeness statistics need at least {(skip + WINDOW + MIN_GAP + 2) / FPS:.1f} s of motion, "
            f"got {motion.duration:.1f} s"
        )
    roles = BodyRoles.of(motion.skeleton)
    rotations, positions = motion.world()
    rotations, positions = rotations[skip:], positions[skip:] * centimetres_per_unit
    across = positions[:, roles.hip_joints[0]] - positions[:, roles.hip_joints[1]]
    across[:, 1] = 0.0
    x = across / np.maximum(np.linalg.norm(across, axis=-1, keepdims=True), 1e-9)
    y = np.broadcast_to(np.array([0.0, 1.0, 0.0]), x.shape)
    z = np.cross(x, y)
    return BodyTrack(positions, rotations, np.stack([x, y, z], axis=1), roles, skip / FPS)


def _angle_deg(q: np.ndarray) -> np.ndarray:
    """Rotation angle in degrees of unit quaternions (..., 4)."""
    return np.degrees(2.0 * np.arccos(np.clip(np.abs(q[..., 0]), 0.0, 1.0)))


def wrist_speed(track: BodyTrack, frames: np.ndarray | None = None) -> np.ndarray:
    """Speed (T,) in cm/s of both wrists in the body frame, averaged over the two (central differences)."""
    speeds = [np.linalg.norm(np.gradient(track.in_body(w), axis=0), axis=-1) * FPS for w in track.roles.wrists]
    speed = np.mean(speeds, axis=0)
    return speed if frames is None else speed[frames]


def near_copy_share(track: BodyTrack) -> float:
    """Share of 2-s windows whose wrist velocity has a Pearson r > 0.8 with a window at least 2 s away."""
    velocity = np.concatenate([np.diff(track.in_body(w), axis=0) for w in track.roles.wrists], axis=1)
    starts = np.arange(0, len(velocity) - WINDOW + 1, STRIDE)
    windows = np.stack([velocity[s : s + WINDOW].ravel() for s in starts])
    windows = windows - windows.mean(axis=1, keepdims=True)
    windows /= np.maximum(np.linalg.norm(windows, axis=1, keepdims=True), 1e-9)
    r = windows @ windows.T
    far = np.abs(starts[:, None] - starts[None, :]) >= MIN_GAP
    best = np.where(far, r, -1.0).max(axis=1)
    return float(np.mean(best > COPY_R))


def pause_drops(track: BodyTrack, pauses: list[tuple[float, float]]) -> tuple[int, int]:
    """(pauses in which the higher wrist came back to its rest height, short pauses counted) for pauses of
    0.3-2 s (times in seconds of the original take) that start after the skipped seconds."""
    hips_y = track.positions[:, track.roles.hips, 1]
    height = np.max([track.positions[:, w, 1] - hips_y for w in track.roles.wrists], axis=0)
    rest = np.percentile(height, 2)
    dropped = counted = 0
    for start, end in pauses:
        if not (SHORT_PAUSE[0] <= end - start <= SHORT_PAUSE[1]) or start < track.start:
            continue
        a = int(round((start - track.start) * FPS))
        b = min(len(height), int(round((end + PAUSE_TAIL_S - track.start) * FPS)) + 1)
        if a >= len(height):
            continue
        counted += 1
        dropped += bool(np.any(height[a:b] <= rest + REST_MARGIN_CM))
    return dropped, counted


def humanlike_statistics(
    motion: Motion, pauses: list[tuple[float, float]] | None = None, centimetres_per_unit: float = 1.0
) -> dict[str, float]:
    """The statistics of STATISTICS for one take (`pause_drops` NaN without pauses; see `pause_drops`)."""
    track = body_track(motion, centimetres_per_unit)
    roles, p = track.roles, track.positions
    wrists = [track.in_body(w) for w in roles.wrists]
    shoulders = [track.in_body(s) for s in roles.shoulders]
    heights = [p[:, w, 1] - p[:, roles.hips, 1] for w in roles.wrists]
    above = [p[:, w, 1] - 0.5 * (p[:, roles.hips, 1] + p[:, s, 1]) for w, s in zip(roles.wrists, roles.shoulders)]
    beyond = np.concatenate([np.abs(w[:, 0]) - np.abs(s[:, 0]) for w, s in zip(wrists, shoulders)])
    relative = quat_mul(quat_inv(track.rotations[:, roles.chest]), track.rotations[:, roles.head])
    turn = quat_mul(relative[1:], quat_inv(relative[:-1]))
    trunk = p[:, roles.neck] - p[:, roles.hips]
    lean = np.degrees(np.arccos(np.clip(trunk[:, 1] / np.maximum(np.linalg.norm(trunk, axis=-1), 1e-9), -1.0, 1.0)))
    left_y, right_y = p[:, roles.wrists[0], 1], p[:, roles.wrists[1], 1]
    corr = float(np.corrcoef(left_y, right_y)[0, 1]) if left_y.std() > 1e-9 and right_y.std() > 1e-9 else 1.0
    dropped, counted = pause_drops(track, pauses) if pauses is not None else (0, 0)
    return {
        "wrist_speed": float(np.mean(wrist_speed(track))),
        "wrist_height": float(np.median(np.concatenate(heights))),
        "above_mid": float(100.0 * np.mean(np.max(above, axis=0) > 0.0)),
        "wrist_sideways_std": float(np.mean([w[:, 0].std() for w in wrists])),
        "beyond_shoulder_p95": float(np.percentile(beyond, 95)),
        "lr_height_corr": corr,
        "head_speed": float(np.mean(_angle_deg(turn)) * FPS),
        "trunk_lean_std": float(lean.std()),
        "near_copy": float(100.0 * near_copy_share(track)),
        "pause_drops": dropped / counted if counted else float("nan"),
        "pauses_counted": float(counted),
    }


def speech_pause_ratio(motion: Motion, pauses: list[tuple[float, float]], centimetres_per_unit: float = 1.0) -> float:
    """Mean wrist speed over speech frames divided by that over pause frames (pauses of at least 0.3 s)."""
    track = body_track(motion, centimetres_per_unit)
    t = track.start + np.arange(len(track.positions)) / FPS
    in_pause = np.zeros(len(t), dtype=bool)
    for start, end in pauses:
        if end - start >= SHORT_PAUSE[0]:
            in_pause |= (t >= start) & (t < end)
    if in_pause.all() or not in_pause.any():
        raise GesturecastError("speech/pause hand speed needs both speech and pauses of at least 0.3 s")
    speed = wrist_speed(track)
    return float(speed[~in_pause].mean() / max(speed[in_pause].mean(), 1e-9))


def heading_drift(motion: Motion) -> float:
    """Degrees the body turned: the unwrapped yaw of the body frame's forward axis, mean of the last second minus
    mean of the first (no seconds skipped)."""
    track = body_track(motion, skip_s=0.0)
    forward = track.body_axes[:, 2]
    yaw = np.degrees(np.unwrap(np.arctan2(forward[:, 0], forward[:, 2])))
    second = int(FPS)
    return float(yaw[-second:].mean() - yaw[:second].mean())


def pauses_between(segments: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """The gaps between consecutive speech segments (sorted, non-overlapping), as (start, end) in seconds."""
    return [(a_end, b_start) for (_, a_end), (b_start, _) in zip(segments, segments[1:]) if b_start > a_end]


def energy_pauses(audio: np.ndarray, sr: int) -> list[tuple[float, float]]:
    """Pauses of at least 0.3 s found in the audio by its energy, for takes without word timings."""
    segments = speech_segments_from_energy(
        audio,
        sr,
        max_silence=SHORT_PAUSE[0] + 2 * PAUSE_MARGIN_S,
        margin=PAUSE_MARGIN_S,
        threshold_db=PAUSE_THRESHOLD_DB,
    )
    return pauses_between(segments)
