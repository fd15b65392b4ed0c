"""Values derived from long-lived objects (a robot, an action database), kept between planning calls.

A database is loaded once and planned with many times, so what the planner derives from it
(layouts, reaches, arc lengths, the structure of a specialised checker) is kept, keyed by
the identity of the objects it came from. The objects are held with the value, so an id
that Python recycles never returns another object's value.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from typing import Generic, TypeVar

__all__ = ["IdentityCache"]

V = TypeVar("V")


class IdentityCache(Generic[V]):
    """A small cache keyed by the identity of some objects plus a hashable extra key; emptied when full."""

    def __init__(self, limit: int = 64) -> None:
        self.limit = limit
        self._items: dict[tuple[tuple[int, ...], Hashable], tuple[tuple[object, ...], V]] = {}

    def get(self, owners: tuple[object, ...], extra: Hashable, build: Callable[[], V]) -> V:
        """The value for (owners, extra), from ``build()`` the first time."""
        key = (tuple(id(o) for o in owners), extra)
        hit = self._items.get(key)
        if hit is not None and all(a is b for a, b in zip(hit[0], owners, strict=True)):
            return hit[1]
        value = build()
        if len(self._items) >= self.limit:
            self._items.clear()
        self._items[key] = (owners, value)
        return value
