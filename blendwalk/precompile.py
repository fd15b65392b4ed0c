"""On a first run, the action planner's kernels compile in a second process while the first does the rest.

Every compiled kernel is compiled once per machine (numba, cached on disk). On this 2-core
machine that is about 35 s of a first ``blendwalk demo``, most of it the action planner's
search loop. :func:`start` compiles that loop in a child process on the other core while the
caller builds the databases and the motion graph and compiles the other kernels
(``warm_up_action_kernels(..., search=False)`` among them); :meth:`Precompile.wait` returns
once the child has put its compiled code in the cache, from which the caller then loads it.
With a warm cache nothing is started.

    python -m blendwalk.precompile ROBOT_TOML ACTION ARM    # what the child runs
"""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

__all__ = ["Precompile", "start", "action_kernels_cached"]

WAIT_S = 180.0  # a child that takes longer than this is stopped (the caller then compiles what is missing)


def action_kernels_cached() -> bool:
    """numba's cache holds the action planner's search loop (then the rest of its kernels are there too)."""
    from planner.actions.blend_search import search_kernel

    cache = getattr(search_kernel, "_cache", None)
    folder = getattr(cache, "cache_path", None)
    if folder is None:  # (numba's cache layout changed: assume warm and start nothing)
        return True
    return any(Path(folder).glob("blend_search.search_kernel-*.nbi"))


@dataclass
class Precompile:
    process: subprocess.Popen[bytes]

    def wait(self, timeout_s: float = WAIT_S) -> bool:
        """Wait for the child; True when it finished cleanly (its kernels are cached)."""
        try:
            return self.process.wait(timeout=timeout_s) == 0
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
            return False


def start(robot_toml: Path, action: str, arm: str) -> Precompile | None:
    """Compile the action planner's kernels in a child process, unless they are cached already."""
    if action_kernels_cached():
        return None
    proc = subprocess.Popen([sys.executable, "-m", "blendwalk.precompile", str(robot_toml), action, arm],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return Precompile(proc)


def _main(argv: list[str]) -> int:
    from planner.whole_body import warm_up_action_kernels

    from .config import load_robot_config
    from .databases import load_action_database

    robot_toml, action, arm = argv
    robot = load_robot_config(robot_toml).robot
    # (built in memory: the parent may be writing the same database cache file)
    warm_up_action_kernels(robot, load_action_database(robot, action, arm, cache_dir=None), rest=False)
    return 0


if __name__ == "__main__":
    raise SystemExit(_main(sys.argv[1:]))
