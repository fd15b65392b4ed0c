"""Progress bars on a terminal (standard error), silent when quiet or when the output is not a terminal."""

from __future__ import annotations

import sys
from collections.abc import Callable

__all__ = ["progress_bar"]

_WIDTH = 30


def progress_bar(label: str, quiet: bool = False) -> Callable[[int, int], None]:
    """A callback ``show(done, total)`` drawing ``label [####......] done/total`` in place; a newline at the end."""
    def show(done: int, total: int) -> None:
        if quiet or not sys.stderr.isatty():
            return
        filled = int(_WIDTH * done / max(total, 1))
        sys.stderr.write(f"\r{label} [{'#' * filled}{'.' * (_WIDTH - filled)}] {done}/{total}")
        if done >= total:
            sys.stderr.write("\n")
        sys.stderr.flush()
    return show
