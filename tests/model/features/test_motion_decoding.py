"""Motion decoding: the streaming twins (RootIntegrator, pose_transforms) give the offline decoding frame for frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gesturecast.model.features.motion_decoding import (
    RootIntegrator,
    features_to_motion,
    integrate_root,
    pose_transforms,
)
from gesturecast.model.features.motion_features import FeatureLayout, motion_to_features
from gesturecast.model.geometry.bvh import read_bvh
from gesturecast.model.geometry.rotations import quat_from_matrix
from gesturecast.model.geometry.skeleton import END_PATTERNS, FINGER_PATTERNS, drop_joints_matching


def test_root_integrator_equals_integrate_root() -> None:
    layout = FeatureLayout(num_joints=2)
    rng = np.random.default_rng(3)
    features = rng.normal(size=(200, layout.dim))
    features[:, layout.root_angular_velocity] *= 3.0
    features[:, layout.root_velocity] += [20.0, 0.0, 10.0]
    rotation, position = integrate_root(features, layout, 30.0)
    integrator = RootIntegrator(layout, 30.0)
    steps = [integrator.step(f) for f in features]
    np.testing.assert_allclose(np.stack([r for r, _ in steps]), rotation, atol=1e-12)
    np.testing.assert_allclose(np.stack([p for _, p in steps]), position, atol=1e-9)
    assert np.abs(position[-1]).max() > 1.0  # the comparison covers real motion
    integrator.reset()
    np.testing.assert_array_equal(integrator.step(features[5])[1], np.zeros(3))


def test_integrators_stepped_together_equal_each_stepped_alone() -> None:
    layout = FeatureLayout(num_joints=2)
    rng = np.random.default_rng(4)
    features = rng.normal(size=(3, 50, layout.dim))
    alone = [RootIntegrator(layout, 30.0) for _ in range(3)]
    together = [RootIntegrator(layout, 30.0) for _ in range(3)]
    for t in range(50):
        rotations, positions = RootIntegrator.step_streams(together, features[:, t])
        for k, integrator in enumerate(alone):
            rotation, position = integrator.step(features[k, t])
            np.testing.assert_array_equal(rotations[k], rotation)
            np.testing.assert_array_equal(positions[k], position)


def test_pose_transforms_equal_the_offline_motion_on_a_real_clip(data_dir: Path) -> None:
    motion = drop_joints_matching(read_bvh(data_dir / "bvh/test_freebvh.bvh"), FINGER_PATTERNS + END_PATTERNS)
    features, layout = motion_to_features(motion)
    skeleton = motion.skeleton
    offline = features_to_motion(features, layout, skeleton, motion.fps)
    integrator = RootIntegrator(layout, motion.fps)
    roots = [integrator.step(f) for f in features]
    root_rotations, root_positions = np.stack([r for r, _ in roots]), np.stack([p for _, p in roots])
    rotations, positions, world_matrices, world_positions, _, _ = pose_transforms(
        features, layout, skeleton, root_rotations, root_positions
    )
    world_rotations, world = offline.world()
    np.testing.assert_allclose(positions, offline.positions, atol=1e-9)
    np.testing.assert_allclose(np.abs(np.sum(rotations * offline.rotations, axis=-1)), 1.0, atol=1e-9)
    np.testing.assert_allclose(world_positions, world, atol=1e-9)
    np.testing.assert_allclose(
        np.abs(np.sum(quat_from_matrix(world_matrices) * world_rotations, axis=-1)), 1.0, atol=1e-9
    )
    assert np.ptp(world, axis=0).max() > 1.0  # the clip moves: the comparison covers real motion
