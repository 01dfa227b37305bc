"""What the platoon manager observes of one CAV at a step (:class:`Seen`), and whether two
CAVs' routes let them platoon (:func:`routes_agree`)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

ROUTE_EDGES = 3
"""How many edges of two vehicles' routes (from their current edges on) must agree for them to
platoon [-]."""


@dataclass(slots=True)
class Seen:
    """One CAV as observed at a step (read only; not ``frozen``: one is made for every CAV at
    every step, and a frozen dataclass's ``__init__`` costs ten times a plain one's)."""

    lane: str
    """Its SUMO lane."""
    speed_mps: float
    """Its speed [m/s]."""
    ahead: str
    """The vehicle directly ahead on its lane (any vehicle); empty: none within range."""
    gap_m: float
    """Bumper gap to ``ahead`` [m] (``inf``: none)."""
    route: tuple[str, ...]
    """Its route's edges from its current edge on (at least
    :data:`ROUTE_EDGES` where the route has them)."""
    red_m: float = math.inf
    """Distance from its front to the stop line of the next traffic light on its route when that
    light is red [m] (``inf``: none, or not red)."""
    yield_m: float = math.inf
    """Distance from its front to the end of its lane when the link it takes there has no right
    of way (SUMO's junction model: it must yield, e.g. a left turn on a minor green, a side
    street, a merge from a ramp) [m] (``inf``: the link has right of way)."""
    pos_m: float = math.nan
    """Its front's position along its lane [m] (middle and front joins compare it across the
    lanes of one edge)."""
    length_m: float = 5.0
    """Its length [m]."""

    @property
    def edge(self) -> str:
        """Its current edge (SUMO's lane id without the index)."""
        return self.lane.rpartition("_")[0]


def routes_agree(a: Sequence[str], b: Sequence[str], edges: int = ROUTE_EDGES) -> bool:
    """Whether routes ``a`` (the follower's, from its current edge) and ``b`` (its
    predecessor's) agree over the next ``edges`` edges: ``a``'s first edges, from the first one
    on ``b``, are ``b``'s, up to the end of the shorter route."""
    if not a or not b:
        return False
    try:
        start = b.index(a[0])  # the follower may still be an edge behind its predecessor
    except ValueError:
        try:
            start = -a.index(b[0])
        except ValueError:
            return False
    if start >= 0:
        a_part, b_part = a[:edges], b[start : start + edges]
    else:
        a_part, b_part = a[-start : -start + edges], b[:edges]
    m = min(len(a_part), len(b_part))
    return m > 0 and a_part[:m] == b_part[:m]
