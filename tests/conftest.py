"""Shared fixtures: the recordings shipped in tests/data, a synthesised take prepared and trained on at test time,
and the ZEGGS take for the few tests about its own skeleton and format (they skip when it is absent)."""

from __future__ import annotations

from pathlib import Path

import pytest

from helpers.corpus import prepare_take, synth_corpus, train_small
from helpers.data import DATA, ZEGGS_ABSENT, find_zeggs

pytest_plugins = ["pytester"]  # tests/helpers/test_prerequisites.py runs pytest inside pytest


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """tests/data: two CMU ARCTIC sentences (speech/) and two BVH clips on other skeletons (bvh/)."""
    return DATA


@pytest.fixture(scope="session")
def zeggs_dir() -> Path:
    """The folder of the ZEGGS take (067_Speech_2_x_1_0 .bvh/.wav, 001_Neutral_0_x_1_0 .wav/.TextGrid); skips
    when absent, as on a fresh clone."""
    path = find_zeggs()
    if path is None:
        pytest.skip(ZEGGS_ABSENT)
    return path


@pytest.fixture(scope="session")
def synth_take(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A one-take `gesturecast synth` corpus (about 20 s: NAME.bvh, NAME.wav, NAME.json word timings)."""
    return synth_corpus(tmp_path_factory.mktemp("synth") / "corpus")


@pytest.fixture(scope="session")
def prepared_take(synth_take: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The synthesised take prepared with `prepare --format folder` (cut at its word timings)."""
    return prepare_take(synth_take, tmp_path_factory.mktemp("prepared") / "data")


@pytest.fixture(scope="session")
def trained_run(prepared_take: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 30-step run of the small config on the prepared take (checkpoint at 15 and 30, loss logged each step)."""
    return train_small(prepared_take, tmp_path_factory.mktemp("run") / "run")
