"""Errors of the bridge package (subclasses of :class:`agent.errors.TriformError`)."""

from __future__ import annotations

from agent.errors import TriformError


class BridgeError(TriformError):
    """Base of the bridge's domain errors."""


class LinkError(BridgeError):
    """A robot link cannot be opened: unknown or unavailable backend, bad backend options."""
