"""Length units of skeletons and skeleton maps, as metres per unit: the one table every conversion to metres reads."""

from __future__ import annotations

from collections.abc import Mapping

#: Metres in one unit of each length unit a skeleton or skeleton map may be given in.
METRES_PER_UNIT: Mapping[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}
#: What a skeleton of unknown units is taken to be in (ZEGGS, GENEA and BEAT are centimetres).
FALLBACK_UNIT = "cm"


def metres_per_unit(units: str) -> float:
    """Metres in one unit of a skeleton's `units`; units the table lacks count as FALLBACK_UNIT."""
    return METRES_PER_UNIT.get(units, METRES_PER_UNIT[FALLBACK_UNIT])
