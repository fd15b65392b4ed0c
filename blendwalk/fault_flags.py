"""Faults injected into the simulated bus from the command line (`sim serve`, `dry-run`).

``--drop RATE`` and ``--corrupt RATE`` lose or corrupt that share of the servos' status packets;
``--silent ID@SECONDS`` makes a servo stop answering, ``--overload ID@SECONDS`` makes it report an
overload (its hardware-error status), ``--vanish SECONDS`` unplugs the port; times are seconds
since the bus was made (simulated time in a dry run, wall time under `sim serve`).
"""

from __future__ import annotations

import argparse
import math
from typing import TYPE_CHECKING

from .errors import UserError

if TYPE_CHECKING:  # sim (MuJoCo) loads only when faults are made: `--help` stays quick
    import sim
    from retarget.servo_map import ServoMap

__all__ = ["add_fault_arguments", "faults_from_args", "FAULTS_HELP"]

FAULTS_HELP = ("faults (simulated bus): --drop/--corrupt RATE in [0, 1]; --silent/--overload ID@SECONDS (repeat for "
               "more servos); --vanish SECONDS; times are seconds since the bus was made")


def add_fault_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("faults", FAULTS_HELP)
    group.add_argument("--drop", type=float, default=0.0, metavar="RATE",
                       help="lose this share of the servos' status packets (0-1; the driver retries, the log counts)")
    group.add_argument("--corrupt", type=float, default=0.0, metavar="RATE",
                       help="corrupt this share of the status packets (a bad checksum)")
    group.add_argument("--silent", action="append", default=[], metavar="ID@SECONDS",
                       help="servo ID stops answering at that time, e.g. --silent 3@1.5")
    group.add_argument("--overload", action="append", default=[], metavar="ID@SECONDS",
                       help="servo ID reports an overload (hardware error) at that time, e.g. --overload 14@2")
    group.add_argument("--vanish", type=float, metavar="SECONDS", help="the port vanishes (unplugged) at that time")


def _rate(value: float, flag: str) -> float:
    if not (math.isfinite(value) and 0.0 <= value <= 1.0):
        raise UserError(f"{flag}: expected a share between 0 and 1 (got {value!r})")
    return value


def _seconds(text: str, flag: str) -> float:
    try:
        t = float(text)
    except ValueError:
        raise UserError(f"{flag}: expected a time in seconds (got {text!r})") from None
    if not (math.isfinite(t) and t >= 0.0):
        raise UserError(f"{flag}: expected a time in seconds, 0 or more (got {text!r})")
    return t


def _at(items: list[str], flag: str, ids: set[int]) -> dict[int, float]:
    out: dict[int, float] = {}
    for item in items:
        head, sep, tail = item.partition("@")
        if not sep:
            raise UserError(f"{flag}: expected ID@SECONDS, e.g. {flag} 3@1.5 (got {item!r})")
        try:
            dxl_id = int(head)
        except ValueError:
            raise UserError(f"{flag}: expected a servo ID before '@' (got {head!r})") from None
        if dxl_id not in ids:
            raise UserError(f"{flag}: no servo with ID {dxl_id} on this bus; IDs are: {', '.join(map(str, sorted(ids)))}")
        out[dxl_id] = _seconds(tail, flag)
    return out


def faults_from_args(args: argparse.Namespace, servo_map: ServoMap) -> sim.Faults | None:
    """The faults the flags ask for, checked against ``servo_map``'s IDs; None when none are asked for."""
    import sim

    ids = set(servo_map.ids)
    faults = sim.Faults(drop_status_rate=_rate(args.drop, "--drop"), corrupt_status_rate=_rate(args.corrupt, "--corrupt"),
                        silent_at_s=_at(args.silent, "--silent", ids), overload_at_s=_at(args.overload, "--overload", ids),
                        vanish_at_s=None if args.vanish is None else _seconds(str(args.vanish), "--vanish"))
    if faults == sim.Faults():
        return None
    return faults
