"""Style exemplars on other skeletons with the shipped default model (the humanoid): a humanoid clip encodes exactly
as it always has, the same motion on a Mixamo rig encodes to nearly the same style, and the ZEGGS take encodes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from gesturecast.model.features.motion_features import motion_to_features
from gesturecast.model.geometry.bvh import read_bvh, write_bvh
from gesturecast.model.geometry.clip_retarget import retarget_clip
from gesturecast.model.geometry.humanoid import humanoid_skeleton
from gesturecast.model.geometry.skeleton import resample, select_joints
from gesturecast.model.inference.pretrained import PretrainedModel, style_vector_problem
from helpers.rigs import as_mixamo


@pytest.fixture(scope="module")
def model() -> PretrainedModel:
    return PretrainedModel.load()


@pytest.fixture(scope="module")
def clips(data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Real mocap on the humanoid (the Mixamo clip of tests/data, retargeted onto it) and the same motion on a Mixamo
    rig of other proportions (helpers.rigs.as_mixamo)."""
    folder = tmp_path_factory.mktemp("clips")
    motion = retarget_clip(read_bvh(data_dir / "bvh/test_freebvh.bvh"), humanoid_skeleton(), "test_freebvh.bvh")
    write_bvh(folder / "humanoid.bvh", motion)
    write_bvh(folder / "mixamo.bvh", as_mixamo(motion))
    return {"humanoid": folder / "humanoid.bvh", "mixamo": folder / "mixamo.bvh"}


def test_a_clip_on_the_models_skeleton_encodes_as_before(model: PretrainedModel, clips: dict) -> None:
    """The clip is read as it always was (joints selected, no retargeting) and encodes as torch's style encoder
    encodes it, to float32 rounding (the numpy encoder: model/inference/numpy_style.py)."""
    motion = select_joints(resample(read_bvh(clips["humanoid"]), model.fps), list(model.skeleton.names))
    features, _ = motion_to_features(motion, model.layout.root_joint, model.layout.forward_axis)
    clip = model.motion_norm.apply(torch.from_numpy(features[:512]).float())
    with torch.no_grad():
        mu, logvar = model.model.encode_style(clip[None])
    got_mu, got_logvar = model.style_distribution(str(clips["humanoid"]))
    np.testing.assert_allclose(got_mu, mu[0].numpy(), rtol=1e-4, atol=2e-5)
    np.testing.assert_allclose(got_logvar, logvar[0].numpy(), rtol=1e-4, atol=2e-5)


def test_the_same_motion_on_a_mixamo_rig_encodes_to_nearly_the_same_style(model: PretrainedModel, clips: dict) -> None:
    humanoid = model.style_distribution(str(clips["humanoid"]))[0]
    mixamo = model.style_distribution(str(clips["mixamo"]))[0]
    spread = min(float(np.linalg.norm(humanoid - mu)) for mu, _ in model.styles.values())  # about 1 to the nearest
    assert float(np.linalg.norm(humanoid - mixamo)) < 1e-3 * spread


def test_the_zeggs_take_as_exemplar(model: PretrainedModel, zeggs_dir: Path) -> None:
    take = zeggs_dir / "067_Speech_2_x_1_0.bvh"
    mu, logvar = model.style_distribution(str(take))
    assert style_vector_problem(mu, logvar) is None
    assert all(not np.array_equal(mu, named) for named, _ in model.styles.values())
