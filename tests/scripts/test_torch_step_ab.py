"""scripts/torch_step_ab.py: its 'before' backend (the modules' own step) makes the poses PackedStep makes, so the A/B
compares the same work; and a short run prints both variants' figures."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))

import torch_step_ab  # noqa: E402

from gesturecast.model.inference.pretrained import PretrainedModel  # noqa: E402
from gesturecast.model.inference.torch_step import TorchStepBackend  # noqa: E402


def test_the_module_step_makes_packed_steps_poses() -> None:
    model = PretrainedModel.load("default")
    lean = TorchStepBackend(model.inference_model)
    modules = torch_step_ab.ModuleStep(lean.model)
    style = model.style_embedding("energetic")
    states = [b.init_state(1, style, model.initial_pose()) for b in (lean, modules)]
    rng = np.random.default_rng(0)
    for t in range(60):
        if t == 30:
            for backend, state in zip((lean, modules), states):
                backend.restyle(state, model.style_embedding("calm"))
        frame = rng.standard_normal((1, 81)).astype(np.float32)
        got, want = (b.step(frame, s)[0] for b, s in zip((lean, modules), states))
        np.testing.assert_allclose(got, want, atol=1e-4)


def test_a_short_run_prints_both_variants(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture) -> None:
    monkeypatch.setattr(sys, "argv", ["torch_step_ab.py", "--frames", "10", "--rounds", "3"])
    torch_step_ab.main()
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0].strip() for line in lines] == ["modules", "PackedStep"]
    assert all("(10 frames)" in line and "whole frame p50" in line for line in lines)
