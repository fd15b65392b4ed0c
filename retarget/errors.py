"""Exception tree of the retarget package."""

from __future__ import annotations

__all__ = ["RetargetError"]


class RetargetError(Exception):
    """Retargeting cannot proceed (a joint the mapping names is missing, no arm matches...)."""
