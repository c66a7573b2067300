"""Proximity by region: an agent hears the robots near it without hearing the whole fleet.

With the safety filter on, an agent must hear every robot that can come within its sensing range, neighbour or
not. Listening on every robot's ``rel/out`` (one pattern) has the router deliver every message to every agent, N x N
in all: about 200,000 deliveries a second for 100 robots at 20 Hz. By region (``network.proximity: cells``), every
agent also puts its relative position under the key of the grid cell its control point is in
(``FLEET/ROBOT/rel/near/CX/CY``, cells ``cell_m`` square in the fleet frame, :func:`cell_of`) and listens on each
cell that comes within :func:`hearing_range_m` plus a hysteresis of an *anchor* point
(``FLEET/*/rel/near/CX/CY``), its neighbours' own ``rel/out`` as before. The anchor is where its own point was when
it last chose the cells; it moves them (:meth:`Region.follow`) once its point is more than the hysteresis away.

Why nothing near is missed: a robot whose last message places it within the hearing range of this agent's point is
within hearing range plus hysteresis of the anchor, so the cell of that message is one listened on. The hearing
range is the one the network emulator relays within (:func:`hearing_range_m`): the sensing range plus how far two
robots can move within a staleness timeout, so the last message heard from a robot leaving it places that robot
outside the sensing range (an agent stops for a robot that goes silent inside it). An agent chooses its first cells
with its first own point, so, as with one pattern for the whole fleet, the robots near it are known to it from their
first messages after that (a period later); until then it knows its neighbours only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

Cell = tuple[int, int]

HEARING_SLACK_M = 0.05
"""Added (m) to the hearing range beyond the motion within a staleness timeout (a message's own spacing)."""
MAX_CELLS_PER_RADIUS = 16
"""The largest hearing radius, in cells: smaller cells than ``radius / 16`` would have an agent declare over 800
subscriptions for a few robots."""


def hearing_range_m(sensing_range_m: float, fastest_m_s: float, timeout_s: float) -> float:
    """How near (m) another robot's last message must place it to be heard: ``sensing_range_m`` (m) plus twice the
    fastest control point's travel (``fastest_m_s``, m/s) within the neighbour timeout (``timeout_s``, s), plus
    :data:`HEARING_SLACK_M`."""
    return sensing_range_m + 2.0 * fastest_m_s * timeout_s + HEARING_SLACK_M


def cell_of(x: float, y: float, cell_m: float) -> Cell:
    """The grid cell (indices) of the point (``x``, ``y``) m, cells ``cell_m`` m square with a corner at the origin."""
    return math.floor(x / cell_m), math.floor(y / cell_m)


def cells_within(x: float, y: float, radius_m: float, cell_m: float) -> frozenset[Cell]:
    """Every cell with a point within ``radius_m`` (m) of (``x``, ``y``) m."""
    lo_i, hi_i = math.floor((x - radius_m) / cell_m), math.floor((x + radius_m) / cell_m)
    lo_j, hi_j = math.floor((y - radius_m) / cell_m), math.floor((y + radius_m) / cell_m)
    r2 = radius_m * radius_m
    out = []
    for i in range(lo_i, hi_i + 1):
        dx = max(i * cell_m - x, 0.0, x - (i + 1) * cell_m)
        for j in range(lo_j, hi_j + 1):
            dy = max(j * cell_m - y, 0.0, y - (j + 1) * cell_m)
            if dx * dx + dy * dy <= r2:
                out.append((i, j))
    return frozenset(out)


@dataclass(frozen=True)
class RegionSpec:
    """How an agent listens by region: cells ``cell_m`` (m) square, those within ``radius_m`` (m, the hearing
    range) plus ``hysteresis_m`` (m) of its anchor."""

    cell_m: float
    radius_m: float
    hysteresis_m: float


@dataclass
class Region:
    """The cells an agent listens on now (:class:`RegionSpec`), and the anchor they were chosen around."""

    spec: RegionSpec
    anchor: tuple[float, float] | None = None
    cells: frozenset[Cell] = field(default_factory=frozenset)

    def follow(self, x: float, y: float) -> tuple[frozenset[Cell], frozenset[Cell]] | None:
        """The cells to add and to drop now that the agent's point is (``x``, ``y``) m, or ``None`` while it is
        within the hysteresis of the anchor (nothing changes)."""
        a, s = self.anchor, self.spec
        if a is not None and (x - a[0]) ** 2 + (y - a[1]) ** 2 <= s.hysteresis_m**2:
            return None
        cells = cells_within(x, y, s.radius_m + s.hysteresis_m, s.cell_m)
        added, dropped = cells - self.cells, self.cells - cells
        self.anchor, self.cells = (x, y), cells
        return added, dropped
