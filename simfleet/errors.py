"""Errors of the simfleet package (subclasses of :class:`agent.errors.TriformError`)."""

from __future__ import annotations

from agent.errors import TriformError


class FleetError(TriformError):
    """A fleet run cannot go on: a process died, the router did not come up, a robot never reported."""
