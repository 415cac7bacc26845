"""Shared fixtures: where the real recordings in ../shared/data live (skip when absent)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

pytest_plugins = ["pytester"]  # tests/test_prerequisites.py runs pytest inside pytest

_REPO = Path(__file__).resolve().parents[1]


def _find_data() -> Path | None:
    env = os.environ.get("GESTURECAST_TEST_DATA")
    candidates = [Path(env)] if env else []
    candidates.append(_REPO.parent / "shared" / "data")
    for path in candidates:
        if (path / "README.md").is_file():
            return path
    return None


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """The folder of real test recordings; tests using it skip when it is absent."""
    path = _find_data()
    if path is None:
        pytest.skip("test data absent: set GESTURECAST_TEST_DATA or place ../shared/data beside the checkout")
    return path


@pytest.fixture(scope="session")
def prepared_zeggs(data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The real ZEGGS take prepared with `prepare --format folder` (energy VAD: it has no transcript)."""
    from gesturecast.model.nets.config import load_config
    from gesturecast.model.training.prepare import PrepareOptions, prepare_dataset

    src = tmp_path_factory.mktemp("zeggs_src")
    for suffix in (".bvh", ".wav"):
        (src / f"067_Speech_2_x_1_0{suffix}").symlink_to(data_dir / "zeggs" / f"067_Speech_2_x_1_0{suffix}")
    out = tmp_path_factory.mktemp("zeggs_prepared") / "data"
    prepare_dataset("folder", src, out, load_config("small").data, PrepareOptions(workers=1))
    return out


TRAIN_STEPS = 30


@pytest.fixture(scope="session")
def trained_run(prepared_zeggs: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 30-step run of the small config on the prepared take (checkpoint at 15 and 30, loss logged each step)."""
    import torch

    from gesturecast.model.nets.config import load_config
    from gesturecast.model.training.train import train, with_overrides

    torch.set_num_threads(1)
    cfg = with_overrides(load_config("small"), batch=8, log_every=1, checkpoint_every=15)
    run = tmp_path_factory.mktemp("run") / "run"
    train(cfg, prepared_zeggs, run, max_steps=TRAIN_STEPS)
    return run
