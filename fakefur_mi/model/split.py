"""The coat split with strands (fakefur_mi.hybrid): the fake fur's share of the density."""

from __future__ import annotations

import dataclasses
from typing import Any, Callable
from .core import Float, FurParams


@dataclasses.dataclass(eq=False, slots=True)
class HybridShare:
    """The fake fur's share of a coat split with strands (fakefur_mi.hybrid): ``fake(v)``
    its density along the path from the skin along v, ``density`` the full coat's."""
    fake: Callable[[Any], Any]
    density: Any


def with_density(p: FurParams, density: Float) -> FurParams:
    """A copy of the coat ``p`` (a FurParams) with another density."""
    return dataclasses.replace(p, density=density)
