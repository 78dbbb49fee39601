"""Lazy public names for a package's ``__init__`` (PEP 562), so importing it loads nothing."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any


def lazy_names(package: str, namespace: dict, api: dict[str, str]) -> tuple[Callable, Callable]:
    """``(__getattr__, __dir__)`` for ``package``: ``api`` maps each public name to the module
    that defines it, imported on first use and then kept in ``namespace`` (the package's
    globals), so later lookups skip the hook."""

    def getattr_(name: str) -> Any:
        if name not in api:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(api[name]), name)
        namespace[name] = value
        return value

    def dir_() -> list[str]:
        return sorted(set(namespace) | set(api))

    return getattr_, dir_
