"""Parsing the held-out style region, testing styles against it and drawing styles inside it."""

from __future__ import annotations

import pytest

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.evaluation.region import held_out_styles, in_region, parse_region


def test_region_parsing_membership_and_sampling():
    region = parse_region("height>0.7,extent<0.4")
    assert region == [("height", ">", 0.7), ("extent", "<", 0.4)]
    styles = held_out_styles("height>0.7,extent<0.4", 20, seed=1)
    assert all(in_region(s.as_dict(), region) for s in styles)
    assert len({s.rate for s in styles}) == 20
    assert not in_region({**styles[0].as_dict(), "height": 0.5}, region)
    for bad in ("height>>0.7", "size<0.3", "height>1.5", "height>0.7,height<0.2"):
        with pytest.raises(GesturecastError):
            held_out_styles(bad, 1)
