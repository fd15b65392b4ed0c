"""Mutation fuzzing of the CLI's inputs, run by tests/test_fuzz.py in a child process under a 4 GB memory limit.

    python -m tests.fuzz_cli --work DIR --seed S --cases N

Copies the shipped configs into DIR, writes a small plan, its log and a short BVH clip there, then for each case
mutates one input (robot or scene TOML, URDF, PLY/PCD/STL/OBJ obstacle, BVH, plan file, MCAP log) with a seeded
mutation (numbers replaced by extremes, bytes flipped, lines dropped or repeated, a non-UTF-8 byte, a NUL, a cut)
and runs the command that reads it through ``blendwalk.cli.main``. Prints one JSON line per case: the input, the
mutation, the exit code and stderr, or the exception that escaped. A segfault or the memory limit ends the process:
the last line printed names the case.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import random
import re
import resource
import shutil
import sys
import traceback
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
MEMORY_LIMIT_BYTES = 4 << 30
EXTREMES = (b"1e308", b"-1e308", b"inf", b"nan", b"0", b"-1", b"1e-9", b"1e9", b'"x"', b"[]", b"4000000000",
            b"\xc2\xb2", b"1e6")


def _text_mutation(rng: random.Random, data: bytes) -> tuple[str, bytes]:
    op = rng.choice(["number", "number", "number", "byte", "drop_line", "repeat_line", "non_utf8", "nul", "cut"])
    lines = data.splitlines(keepends=True)
    if op == "number":
        found = list(re.finditer(rb"-?\d+(\.\d+)?(e-?\d+)?", data))
        if found:
            m = rng.choice(found)
            value = rng.choice(EXTREMES)
            return f"number at {m.start()} -> {value!r}", data[:m.start()] + value + data[m.end():]
    if op == "drop_line" and lines:
        k = rng.randrange(len(lines))
        return f"drop line {k + 1}", b"".join(lines[:k] + lines[k + 1:])
    if op == "repeat_line" and lines:
        k = rng.randrange(len(lines))
        return f"repeat line {k + 1}", b"".join(lines[:k + 1] + lines[k:])
    at = rng.randrange(len(data) + 1)
    if op == "non_utf8":
        return f"0xff at {at}", data[:at] + b"\xff\xfe" + data[at:]
    if op == "nul":
        return f"NUL at {at}", data[:at] + b"\x00" + data[at:]
    if op == "cut":
        return f"cut at {at}", data[:at]
    b = bytearray(data)
    if b:
        b[min(at, len(b) - 1)] = rng.randrange(256)
    return f"byte at {at}", bytes(b)


def _binary_mutation(rng: random.Random, data: bytes) -> tuple[str, bytes]:
    b = bytearray(data)
    op = rng.choice(["flip", "flip", "cut", "zero", "uint32"])
    at = rng.randrange(max(1, len(b) - 4))
    if op == "flip":
        for _ in range(rng.randint(1, 8)):
            b[rng.randrange(len(b))] = rng.randrange(256)
        return "bytes flipped", bytes(b)
    if op == "cut":
        return f"cut at {at}", bytes(b[:at])
    if op == "zero":
        b[at:at + 64] = bytes(len(b[at:at + 64]))
        return f"zeros at {at}", bytes(b)
    b[at:at + 4] = (4_000_000_000).to_bytes(4, "little")
    return f"4e9 at {at}", bytes(b)


def _setup(work: Path) -> dict[str, tuple[Path, list[str], bool]]:
    """The inputs: name -> (file, the command that reads it, binary)."""
    from blendwalk.cli import main
    from blendwalk.config import load_robot_config
    from blendwalk.planfile import PlanFile, save_plan

    if work.exists():
        shutil.rmtree(work)
    shutil.copytree(ROOT / "configs", work / "configs", ignore=shutil.ignore_patterns("*.py", "walk"))
    cfg = load_robot_config("bw_humanoid")
    t = np.linspace(0.0, 0.3, 4)
    q = np.repeat(cfg.robot.home()[None], len(t), axis=0)
    scenes, robots, assets = work / "configs/scenes", work / "configs/robots", work / "configs/scenes/assets"
    plan = save_plan(work / "plan.npz", PlanFile(str(robots / "bw_humanoid.toml"), str(scenes / "point_over.toml"),
                                                 cfg.robot.joint_names, t, q, {"scene": "fuzz"}))
    log = work / "log.mcap"
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["dry-run", str(plan), "--no-physics", "--log", str(log)]) == 0
    clip = (ROOT / "configs/actions/point/point_00_straight.bvh").read_text().splitlines()
    frames = clip.index("MOTION")
    short = clip[:frames + 1] + ["Frames: 5", clip[frames + 2]] + clip[frames + 3:frames + 8]
    (work / "clip.bvh").write_text("\n".join(short) + "\n")
    robot_check = ["check", str(robots / "bw_humanoid.toml")]
    return {
        "scene": (scenes / "light_switch.toml", ["check", str(scenes / "light_switch.toml")], False),
        "robot": (robots / "bw_humanoid.toml", robot_check, False),
        "urdf": (robots / "bw_humanoid.urdf", robot_check, False),
        "ply": (assets / "cabinet.ply", ["check", str(scenes / "point_over.toml")], True),
        "pcd": (assets / "fruit_bowl.pcd", ["check", str(scenes / "pour_table.toml")], True),
        "stl": (assets / "mug.stl", ["check", str(scenes / "pour_table.toml")], True),
        "obj": (assets / "plant.obj", ["check", str(scenes / "light_switch.toml")], False),
        "bvh": (work / "clip.bvh", ["retarget", str(work / "clip.bvh"), "--robot", "bw_upper"], False),
        "plan": (plan, ["dry-run", str(plan), "--no-physics", "--log", str(work / "out.mcap")], True),
        "log": (log, ["review", str(log), "--out", str(work / "review")], True),
    }


def run_case(argv: list[str]) -> dict[str, object]:
    from blendwalk.cli import main

    out, err = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(argv)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 2
    except BaseException as exc:  # the finding itself: anything that escapes main is a traceback for the user
        return {"escaped": f"{type(exc).__name__}: {exc}"[:300], "where": traceback.format_exc()[-600:]}
    return {"exit": code, "stderr": err.getvalue()[-400:]}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cases", type=int, default=60)
    args = ap.parse_args()
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT_BYTES, MEMORY_LIMIT_BYTES))
    inputs = _setup(args.work)
    originals = {name: path.read_bytes() for name, (path, _, _) in inputs.items()}
    rng = random.Random(args.seed)
    names = sorted(inputs)
    for k in range(args.cases):
        name = names[k % len(names)]
        path, argv, binary = inputs[name]
        mutate: Callable[[random.Random, bytes], tuple[str, bytes]] = \
            _binary_mutation if binary and rng.random() < 0.7 else _text_mutation
        what, data = mutate(rng, originals[name])
        path.write_bytes(data)
        print(json.dumps({"case": k, "input": name, "mutation": what}), flush=True)
        result = run_case(argv)
        print(json.dumps({"case": k, "input": name, "mutation": what, **result}), flush=True)
        path.write_bytes(originals[name])
    return 0


if __name__ == "__main__":
    sys.exit(main())
