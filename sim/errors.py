"""Exception type of the sim package."""

from __future__ import annotations

__all__ = ["SimError"]


class SimError(Exception):
    """Base class of every error raised by :mod:`sim`."""
