"""``mypyc_attr`` for the modules :mod:`deckland.speedups` compiles: mypy_extensions' when installed (the dev tools),
else a no-op, so that those modules stay plain Python on an install without mypy (the services' own)."""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

_C = TypeVar("_C")

try:
    from mypy_extensions import mypyc_attr
except ImportError:  # plain Python: no hints needed

    def mypyc_attr(*_attrs: str, **_kwattrs: object) -> Callable[[_C], _C]:
        return lambda cls: cls

__all__ = ["mypyc_attr"]
