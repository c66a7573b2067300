"""Errors of the agent package. The CLI turns them into exit codes; nothing else does."""

from __future__ import annotations


class TriformError(Exception):
    """Base of every domain error in triform."""


def one_line(text: str) -> str:
    """``text`` with line breaks and other control characters escaped, so a problem stays one line."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


class FormationError(TriformError):
    """A formation file or mapping is invalid.

    ``problems`` holds one line per problem, each naming the file and the field.
    """

    def __init__(self, source: str, problems: list[str]) -> None:
        self.source = one_line(source)
        self.problems = [one_line(p) for p in problems]
        super().__init__("\n".join(f"{self.source}: {p}" for p in self.problems))


class ConfigError(TriformError):
    """A configuration file (scenario, fleet, zenoh) is invalid; one line per problem."""

    def __init__(self, source: str, problems: list[str]) -> None:
        self.source = one_line(source)
        self.problems = [one_line(p) for p in problems]
        super().__init__("\n".join(f"{self.source}: {p}" for p in self.problems))


class DomainError(TriformError):
    """A state lies outside the law's domain: two connected agents at or inside ``delta``."""


class CodecError(TriformError):
    """A message could not be decoded or fails validation (it is counted and dropped)."""
