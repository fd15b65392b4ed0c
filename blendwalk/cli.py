"""The ``blendwalk`` command line."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from . import __version__
from .errors import USER_ERRORS, UserError

__all__ = ["build_parser", "main"]

EXIT_USER_ERROR = 2


def _say(quiet: bool) -> Callable[[str], None]:
    def say(text: str) -> None:
        if not quiet:
            print(text, flush=True)
    return say


def cmd_demo(args: argparse.Namespace) -> int:
    from .demo import run_demo

    run_demo(Path(args.out), _say(args.quiet))
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    import planner

    from .config import load_robot_config, shipped_scene

    for item in args.files:
        path = Path(item)
        kind = args.kind
        if kind == "auto":
            kind = "scene" if "scenes" in path.parts or (not path.exists() and item in ("light_switch", "point_over",
                                                                                      "pour_table")) else "robot"
            if path.exists():
                text = path.read_text(encoding="utf-8", errors="replace")
                kind = "robot" if "[robot]" in text else "scene"
        if kind == "robot":
            cfg = load_robot_config(item)
            r = cfg.robot
            print(f"{item}: robot {r.name!r}, {r.tree.n_q} joints, {len(r.capsules)} capsules, arms "
                  f"{', '.join(f'{n} ({len(a.joint_names)} DOF)' for n, a in r.arms.items())}, "
                  f"{'legged' if r.legged else 'no legs'}, {len(cfg.servo_map.servos)} servos on "
                  f"{cfg.servo_map.bus.port} @ {cfg.servo_map.bus.baud_rate} baud, {r.total_mass_kg:.2f} kg: OK")
        else:
            s = planner.load_scene(shipped_scene(item))
            print(f"{item}: scene {s.name!r}, action {s.target.action!r}, {len(s.obstacles)} obstacles "
                  f"({s.triangle_count} triangles): OK")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="blendwalk",
        description="Plan humanlike actions (point, reach, press, pour) for Dynamixel humanoids among obstacles.",
        epilog="examples:\n  blendwalk demo                      # the light-switch demo on the embedded data\n"
               "  blendwalk check configs/robots/op3.toml configs/scenes/pour_table.toml\n\n"
               "Run 'blendwalk COMMAND --help' for the options of a command.",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"blendwalk {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("demo", help="run the demo on the embedded default data",
                       description="Load the light-switch scene and the default robot, check collisions, draw pictures.",
                       epilog="example:\n  blendwalk demo --out out/demo",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="out/demo", help="folder for the pictures and logs (default: out/demo)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("check", help="validate robot and scene files",
                       description="Load robot TOMLs (with their URDF and servo map) and scene TOMLs; report the first "
                                   "problem of each as 'file: field: expected ... (got ...)'.",
                       epilog="examples:\n  blendwalk check configs/robots/bw_humanoid.toml\n"
                              "  blendwalk check light_switch point_over --kind scene",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("files", nargs="+", help="robot or scene TOML files (shipped scenes and robots by bare name)")
    p.add_argument("--kind", choices=("auto", "robot", "scene"), default="auto", help="what the files are (default: guess)")
    p.set_defaults(func=cmd_check)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_USER_ERROR
    try:
        return int(args.func(args))
    except USER_ERRORS as exc:
        print(f"blendwalk: error: {exc}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print("blendwalk: interrupted", file=sys.stderr)
        return 130


__all__ += ["UserError"]
