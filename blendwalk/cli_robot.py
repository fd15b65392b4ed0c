"""The bring-up commands: ``robot init`` (a robot from a maker's URDF) and ``calibrate`` (offsets and directions)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from .errors import UserError

__all__ = ["TerminalPerson", "add_robot_commands"]


def _package_dirs(items: list[str] | None) -> dict[str, Path]:
    out = {}
    for item in items or []:
        name, sep, folder = item.partition("=")
        if not sep or not name or not folder:
            raise UserError(f"--package-dir: expected NAME=DIR (e.g. op3_description=~/op3_description), got {item!r}")
        out[name] = Path(folder).expanduser()
    return out


def _ids_file(path: str | None) -> dict[str, int] | None:
    if path is None:
        return None
    from planner.model.config_fields import Fields, load_toml

    p = Path(path)
    f = Fields(load_toml(p), p)
    return {k: int(f.number(k, minimum=0, maximum=252)) for k in f.keys()}


def cmd_robot_init(args: argparse.Namespace) -> int:
    from .robot_init import init_robot

    found = None
    if args.port:
        from drivers import DynamixelBus

        with DynamixelBus(args.port, args.protocol, args.baud) as bus:
            scanned = bus.scan(range(args.first_id, args.last_id + 1))
        if not scanned:
            raise UserError(f"no servo answered on {args.port} at {args.baud} baud (protocol {args.protocol}); "
                            "check power and baud rate (blendwalk scan), or leave out --port")
        unknown = [f"{i.id} (model number {i.model_number})" for i in scanned.values() if not i.model]
        if unknown:
            raise UserError(f"servo {', '.join(unknown)} on {args.port}: a model blendwalk has no control table for")
        found = {i.id: i.model for i in scanned.values()}
        print(f"found {len(found)} servos on {args.port}: " + ", ".join(f"{i} {m}" for i, m in sorted(found.items())))
    result = init_robot(args.urdf, args.out, packages=_package_dirs(args.package_dir), name=args.name,
                        model=args.model, ids=_ids_file(args.ids), found_models=found,
                        port=args.port or "/dev/ttyUSB0", baud_rate=args.baud)
    print(f"wrote {result.robot_toml} and {result.urdf}")
    for line in result.decided:
        print(f"  - {line}")
    if result.undecided:
        print("to settle by hand (edit the TOML or the URDF):")
        for line in result.undecided:
            print(f"  ! {line}")
    print(f"next: hold the robot in its home posture and run 'blendwalk calibrate --robot {result.robot_toml}'; "
          f"then 'blendwalk check {result.robot_toml} --port PORT', a dry run with the physics twin, and a first "
          "'execute --speed-scale 0.25'")
    return 0


class TerminalPerson:
    """The person at the terminal (``--yes`` answers the go-ahead questions, never the what-did-you-see ones)."""

    def __init__(self, yes: bool = False) -> None:
        self.yes = yes

    @staticmethod
    def _ask(question: str) -> str:
        if not sys.stdin.isatty():
            raise UserError("calibrate asks what the robot did: run it in a terminal")
        return input(question + " ").strip().lower()

    def ready(self, posture: str) -> bool:
        print("torque is off on every servo.")
        return self._ask(f"hold the robot in {posture}: ready? [y/N]") in ("y", "yes")

    def go_ahead(self, joint: str, servo_id: int, delta_deg: float) -> bool:
        return self.yes or self._ask(f"turn {joint} (ID {servo_id}) {delta_deg:.0f} deg and back? [y/N]") in ("y", "yes")

    def moved_positive(self, joint: str, picture: Path | None) -> bool | None:
        where = f" (the picture {picture} shows the positive way)" if picture else ""
        a = self._ask(f"did {joint} move the URDF's positive way{where}? [y = yes / n = the other way / ? = not sure]")
        return True if a in ("y", "yes") else False if a in ("n", "no") else None

    def turn_by_hand(self, joint: str, picture: Path | None) -> bool:
        where = f" (the picture {picture} shows it)" if picture else ""
        return self._ask(f"{joint} is at a limit at the home posture, so it is not driven: turn it a few degrees the "
                         f"positive way by hand{where}, hold it, then answer: done? [y/N]") in ("y", "yes")


def cmd_calibrate(args: argparse.Namespace) -> int:
    from drivers import MonotonicClock

    from .calibrate import calibrate
    from .cli import _checked_bus
    from .config import load_robot_config

    cfg = load_robot_config(args.robot)
    if cfg.servo_map.source is None or not str(cfg.servo_map.source).endswith(".toml"):
        raise UserError(f"{args.robot}: calibrate writes into the robot TOML; give its path")
    port = args.port or cfg.servo_map.bus.port
    joints = [j.strip() for j in args.joints.split(",") if j.strip()] if args.joints else None
    pictures = Path(args.pictures) if args.pictures else cfg.servo_map.source.parent / "calibration"
    with _checked_bus(port, cfg.servo_map, cfg.robot.name) as bus:
        report = calibrate(bus, cfg, TerminalPerson(args.yes), MonotonicClock(), delta_rad=math.radians(args.delta_deg),
                           pictures=pictures, joints=joints, restart=args.restart, say=print)
    left = report.unmeasured
    print(f"calibration written to {report.robot_toml} ({len(report.joints) - len(left)} of {len(report.joints)} "
          f"directions measured; progress in {report.state})")
    for j in left:
        print(f"  not measured: {j.joint} (ID {j.servo_id}): {j.outcome}")
    return 0 if not left else 1


def add_robot_commands(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("robot", help="bring up your own robot: a robot TOML and servo map from a maker's URDF",
                       description="Commands for a robot of your own.",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       epilog="examples, in the order a careful person takes them (README, 'Your own robot'):\n"
                              "  blendwalk robot init --urdf my_robot.urdf.xacro --out my_robot/\n"
                              "  blendwalk calibrate --robot my_robot/my_robot.toml --port /dev/ttyUSB0\n"
                              "  blendwalk check my_robot/my_robot.toml --port /dev/ttyUSB0\n"
                              "  blendwalk dry-run light_switch --robot my_robot/my_robot.toml\n"
                              "  blendwalk execute out/plan.npz --robot my_robot/my_robot.toml --speed-scale 0.25")
    robot_sub = p.add_subparsers(dest="robot_command", metavar="ROBOT_COMMAND", required=True)
    q = robot_sub.add_parser(
        "init", help="write a robot TOML and servo map from a URDF or xacro",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Read a maker's URDF (xacro is expanded; package:// and relative mesh paths resolved), propose "
                    "arms, end effectors, head and legs from the kinematic tree and joint names, add the hand tips, "
                    "soles and camera the planner needs, choose a home posture (arms down), and write NAME.urdf and "
                    "NAME.toml into --out. Missing collision meshes become boxes from the link's inertia. With "
                    "--port the bus is scanned and servo IDs and models come from it. It prints what it decided "
                    "and what it could not.",
        epilog="examples:\n"
               "  blendwalk robot init --urdf robotis_op3_description/urdf/robotis_op3.urdf.xacro --out op3_mine/\n"
               "  blendwalk robot init --urdf arm.urdf --package-dir my_arm=~/ws/src/my_arm --ids ids.toml --out a/\n"
               "  blendwalk robot init --urdf robot.urdf --port /dev/ttyUSB0 --baud 1000000 --out r/")
    q.add_argument("--urdf", required=True, help="the maker's URDF or xacro file")
    q.add_argument("--out", required=True, help="folder to write NAME.urdf and NAME.toml into")
    q.add_argument("--name", help="robot name (default: the URDF's)")
    q.add_argument("--package-dir", action="append", metavar="NAME=DIR",
                   help="where ROS package NAME is, for package:// paths and xacro's $(find NAME) (repeatable; "
                        "default: the package.xml above the URDF)")
    q.add_argument("--model", default="XM430-W350",
                   help="servo model of every joint when no bus is scanned (default XM430-W350)")
    q.add_argument("--ids", metavar="FILE", help="TOML of joint = servo ID (default: from the bus, or 1..N in the "
                                                 "URDF's joint order)")
    q.add_argument("--port", help="scan this bus for servo IDs and models")
    q.add_argument("--baud", type=int, default=1_000_000, help="the bus's baud rate (default 1000000)")
    q.add_argument("--protocol", type=float, default=2.0, choices=(1.0, 2.0), help="protocol (default 2.0)")
    q.add_argument("--first-id", type=int, default=0, help="first ID scanned (default 0)")
    q.add_argument("--last-id", type=int, default=252, help="last ID scanned (default 252)")
    q.set_defaults(func=cmd_robot_init)

    p = sub.add_parser(
        "calibrate", help="measure the servos' zero offsets and directions on the robot",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="With the robot held in its home posture (the robot TOML's [robot.home_posture]: for robots "
                    "from 'robot init', legs straight and arms hanging down), read every servo (torque off) and "
                    "write the zero offsets into the robot TOML. Then, joint by joint and only with your go-ahead, "
                    "turn each servo a few degrees and back and ask whether the joint moved the URDF's positive way "
                    "(a picture per joint shows it); a joint at a limit at home is turned by you, by hand. A joint "
                    "that would collide is refused. Progress is saved after each joint: run it again to resume.",
        epilog="examples:\n  blendwalk calibrate --robot my_robot/my_robot.toml --port /dev/ttyUSB0\n"
               "  blendwalk calibrate --robot my_robot/my_robot.toml --joints r_el,l_el --restart")
    p.add_argument("--robot", required=True, help="the robot TOML to calibrate (it is rewritten)")
    p.add_argument("--port", help="device path (default: the servo map's)")
    p.add_argument("--joints", help="only these joints' directions, comma-separated (default: all)")
    p.add_argument("--delta-deg", type=float, default=5.0, help="how far each joint is turned (default 5)")
    p.add_argument("--pictures", help="folder for the joint pictures (default: calibration/ beside the TOML)")
    p.add_argument("--restart", action="store_true", help="forget saved progress and start with the offsets")
    p.add_argument("--yes", action="store_true", help="answer yes to every go-ahead question")
    p.set_defaults(func=cmd_calibrate)
