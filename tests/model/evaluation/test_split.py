"""Each test take's exemplar: the nearest other take in style space, of the same preset when there is one."""

from __future__ import annotations

import pytest

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.evaluation.split import choose_exemplars
from helpers.takes import make_take


def test_exemplars_are_nearest_other_take_of_the_same_preset_or_any_label():
    takes = [
        make_take("a", "calm", [0.1]),
        make_take("b", "calm", [0.9]),
        make_take("c", "energetic", [0.12]),
        make_take("d", "custom", [0.3, 0.3]),
        make_take("e", "custom", [0.3, 0.3]),
        make_take("f", "tired", [0.8], group=1),
    ]
    chosen = choose_exemplars(takes)
    assert chosen[0] == 1  # same preset label wins over the nearer energetic take
    assert chosen[2] == 0  # the only energetic take: nearest of any label
    assert chosen[3] == 4 and chosen[4] == 3  # custom twins with the same style vector
    assert chosen[5] != 5  # alone in its corpus: any other take
    with pytest.raises(GesturecastError):
        choose_exemplars(takes[:1])
