"""Front doors that cost nothing until used: a package names its public objects in ``__all__`` and imports the
module behind one only when that name is first read (PEP 562), so ``import simfleet.world.scenario`` does not
pull in Zenoh, numba or matplotlib through a package ``__init__``."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping


def lazy_exports(package: str, names: Mapping[str, str]) -> Callable[[str], object]:
    """A module ``__getattr__`` serving each of ``names`` (public name -> module path) from its module."""

    def __getattr__(name: str) -> object:  # noqa: N807 (the module hook PEP 562 names)
        module = names.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(module), name)

    return __getattr__
