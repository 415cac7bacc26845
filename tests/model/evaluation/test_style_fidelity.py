"""Style fidelity against the ceiling that the exemplars allow."""

from __future__ import annotations

import pytest

from gesturecast.model.evaluation.metrics import pearson_r
from gesturecast.model.evaluation.split import choose_exemplars
from gesturecast.model.evaluation.style_fidelity import style_fidelity
from gesturecast.model.synth.style import AXES
from helpers.takes import make_take


def test_style_fidelity_reports_the_ceiling_the_exemplars_allow():
    """Twins a/b and c/d; a model that copies its exemplar's statistic exactly scores r_vs_exemplar 1, and its r
    against the truth equals the ceiling r(truth, exemplar truth)."""
    takes = [make_take(n, "custom", [v, v]) for n, v in (("a", 0.1), ("b", 0.1), ("c", 0.9), ("d", 0.9))]
    truth = [{axis: value for axis in AXES} for value in (1.0, 2.0, 5.0, 8.0)]
    exemplars = choose_exemplars(takes)
    assert exemplars == [1, 0, 3, 2]
    copied = [truth[e] for e in exemplars]
    stats = style_fidelity(takes, exemplars, truth, copied)["statistics"]["extent"]
    ceiling = pearson_r([1.0, 2.0, 5.0, 8.0], [2.0, 1.0, 8.0, 5.0])
    assert stats["r_vs_exemplar"] == pytest.approx(1.0)
    assert stats["r_exemplar_truth"] == pytest.approx(ceiling) and stats["r_all"] == pytest.approx(ceiling)
    assert ceiling < 0.95
