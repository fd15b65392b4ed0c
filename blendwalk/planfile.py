"""Plan files: what ``blendwalk plan`` writes and ``dry-run``/``execute``/``render`` read (npz, versioned)."""

from __future__ import annotations

import json
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from retarget import joint_mismatch, times_problem

from .errors import UserError

__all__ = ["PlanFile", "save_plan", "load_plan", "plan_file_of", "footstep_rows", "PLAN_SCHEMA", "require_plan_fits",
           "gait_summary", "walk_speed_m_s", "cruise_speed_m_s"]

PLAN_SCHEMA = 2  # 2: the whole body (root poses per sample, footsteps, the walk's root path, the hand-over time)
_READABLE = (1, 2)
_EMPTY = {"root_in_world": np.zeros((0, 4, 4)), "footsteps": np.zeros((0, 5)), "root_path": np.zeros((0, 4))}


@dataclass(frozen=True)
class PlanFile:
    robot: str  # robot TOML path
    scene: str  # scene TOML path
    joint_names: tuple[str, ...]
    times_s: np.ndarray
    q_rad: np.ndarray
    summary: dict[str, Any]
    root_in_world: np.ndarray = field(default_factory=lambda: _EMPTY["root_in_world"])  # (N, 4, 4) or empty
    footsteps: np.ndarray = field(default_factory=lambda: _EMPTY["footsteps"])  # (K, 5): side (0 left), x, y, yaw, t
    root_path: np.ndarray = field(default_factory=lambda: _EMPTY["root_path"])  # (n, 4): t, x, y, yaw of the walk
    handover_t_s: float = 0.0  # when the walk ends and the action starts

    def q_in_order(self, joint_names: tuple[str, ...] | list[str]) -> np.ndarray:
        """(N, len(joint_names)) joint angles in the order of ``joint_names`` (a robot's), by name."""
        return self.q_rad[:, [self.joint_names.index(n) for n in joint_names]]

    def base_poses(self, fallback: np.ndarray) -> np.ndarray:
        """(N, 4, 4) root poses: the plan's own, or ``fallback`` (4x4) repeated for a plan made in place."""
        if len(self.root_in_world) == len(self.times_s):
            return self.root_in_world
        return np.repeat(np.asarray(fallback)[None], len(self.times_s), axis=0)


def save_plan(path: Path, plan: PlanFile) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, schema=PLAN_SCHEMA, robot=plan.robot, scene=plan.scene, joint_names=np.array(plan.joint_names),
             times_s=plan.times_s, q_rad=plan.q_rad, summary=json.dumps(plan.summary),
             root_in_world=plan.root_in_world, footsteps=plan.footsteps, root_path=plan.root_path,
             handover_t_s=plan.handover_t_s)
    tmp.replace(path)
    return path


def load_plan(path: str | Path) -> PlanFile:
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: no such plan file")
    try:
        with np.load(path, allow_pickle=False) as z:
            schema = int(z["schema"])
            if schema not in _READABLE:
                raise UserError(f"{path}: plan schema {schema}; this version reads "
                                f"{', '.join(map(str, _READABLE))} (re-run 'blendwalk plan')")
            extra = {k: z[k] for k in _EMPTY if k in z.files}
            plan = PlanFile(str(z["robot"]), str(z["scene"]), tuple(str(n) for n in z["joint_names"]), z["times_s"],
                            z["q_rad"], json.loads(str(z["summary"])), **extra,
                            handover_t_s=float(z["handover_t_s"]) if "handover_t_s" in z.files else 0.0)
    except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        raise UserError(f"{path}: not a blendwalk plan file, or a damaged one ({type(exc).__name__}: "
                        f"{str(exc)[:120]}); re-run 'blendwalk plan'") from None
    _check_fields(path, plan)
    return plan


def _check_fields(path: Path, plan: PlanFile) -> None:
    """Every field of a plan read from a file: shape, dtype, finite, times increasing; :class:`UserError` naming the
    field otherwise."""
    if not isinstance(plan.summary, dict):
        raise UserError(f"{path}: summary: expected a JSON object, got {type(plan.summary).__name__}")
    problem = times_problem(plan.times_s)
    if problem:
        raise UserError(f"{path}: times_s: {problem}")
    if plan.q_rad.shape != (len(plan.times_s), len(plan.joint_names)):
        raise UserError(f"{path}: q_rad is {plan.q_rad.shape}; expected (samples, joints) = "
                        f"({len(plan.times_s)}, {len(plan.joint_names)})")
    if not np.issubdtype(plan.q_rad.dtype, np.floating) or not np.all(np.isfinite(plan.q_rad)):
        raise UserError(f"{path}: q_rad must hold finite angles in radians (dtype {plan.q_rad.dtype})")
    dup = sorted({n for n in plan.joint_names if plan.joint_names.count(n) > 1})
    if dup:
        raise UserError(f"{path}: joint_names: {', '.join(dup)} named more than once")
    n = len(plan.times_s)
    for name, arr, shapes in (("root_in_world", plan.root_in_world, ((0, 4, 4), (n, 4, 4))),
                              ("footsteps", plan.footsteps, None), ("root_path", plan.root_path, None)):
        width = _EMPTY[name].shape[1:]
        ok_shape = arr.shape in shapes if shapes is not None else (arr.ndim == 1 + len(width) and arr.shape[1:] == width)
        if not ok_shape:
            want = " or ".join(str(s) for s in shapes) if shapes is not None else f"(rows, {', '.join(map(str, width))})"
            raise UserError(f"{path}: {name} is {arr.shape}; expected {want}")
        if not np.issubdtype(arr.dtype, np.number) or not np.all(np.isfinite(arr)):
            raise UserError(f"{path}: {name} must hold finite numbers (dtype {arr.dtype})")
    t0, t1 = float(plan.times_s[0]), float(plan.times_s[-1])
    if not (np.isfinite(plan.handover_t_s) and t0 <= plan.handover_t_s <= t1):
        raise UserError(f"{path}: handover_t_s is {plan.handover_t_s}; expected a time within the plan [{t0}, {t1}] s")


def require_plan_fits(source: str | Path, joint_names: tuple[str, ...] | list[str], times_s: np.ndarray,
                      cfg: Any) -> None:
    """Raise :class:`UserError` naming the file when a plan cannot be streamed to the robot of ``cfg`` (a
    :class:`blendwalk.config.RobotConfig`): its joints must be exactly the robot's servo joints, each once, and its
    times finite and increasing. Called before a single packet is sent."""
    mismatch = joint_mismatch(joint_names, cfg.servo_map)
    if mismatch:
        raise UserError(f"{source}: the plan does not match robot {cfg.robot.name!r} ({cfg.servo_map.source}): "
                        f"{mismatch}; pass the robot it was planned for (--robot), or plan it for this one")
    problem = times_problem(times_s)
    if problem:
        raise UserError(f"{source}: times_s: {problem}")


def plan_file_of(robot_path: str, scene_path: str, joint_names: tuple[str, ...], placed: Any,
                 summary: dict[str, Any]) -> PlanFile:
    """The plan file of a :class:`blendwalk.action.PlacedPlan` (its whole-body motion)."""
    wb = placed.whole_body
    summary = {"gait": gait_summary(wb), "walk_speed_m_s": walk_speed_m_s(wb), **summary}
    return PlanFile(robot_path, scene_path, joint_names, wb.t_s, wb.q, summary, wb.root_in_world,
                    footstep_rows(wb.footsteps), wb.root_path, wb.handover_t_s)


def footstep_rows(footsteps: Any) -> np.ndarray:
    """Footsteps as the plan file keeps them: (K, 5) rows of side (0 left, 1 right), x, y, yaw, t."""
    return np.array([[0.0 if f.side == "left" else 1.0, f.x_m, f.y_m, f.yaw_rad, f.t_s] for f in footsteps]
                    ).reshape(-1, 5)


def walk_speed_m_s(wb: Any) -> float | None:
    """The walk's speed: the straight distance from the start to the standing placement over the walk's time
    (its holds included), None without a walk."""
    if wb.walk is None or not wb.footsteps:
        return None
    import math

    a, b = wb.footsteps[:2], wb.footsteps[-2:]
    x0, y0 = 0.5 * (a[0].x_m + a[1].x_m), 0.5 * (a[0].y_m + a[1].y_m)
    x1, y1 = 0.5 * (b[0].x_m + b[1].x_m), 0.5 * (b[0].y_m + b[1].y_m)
    return math.hypot(x1 - x0, y1 - y0) / float(wb.walk.t_s[-1])


def cruise_speed_m_s(wb: Any) -> float | None:
    """The walk's speed between its first and its last landing (straight distance of the root over that time:
    the start and the end holds left out), None with fewer than two steps."""
    if wb.walk is None or len(wb.footsteps) < 4:
        return None
    import numpy as np

    walk = wb.walk
    i0, i1 = (int(np.searchsorted(walk.t_s, s.t_s)) for s in (wb.footsteps[2], wb.footsteps[-1]))
    i1 = min(i1, len(walk.t_s) - 1)
    if i1 <= i0:
        return None
    p0, p1 = walk.root_in_world[i0, :2, 3], walk.root_in_world[i1, :2, 3]
    return float(np.linalg.norm(p1 - p0) / (walk.t_s[i1] - walk.t_s[i0]))


def gait_summary(wb: Any) -> dict[str, float] | None:
    """The walk's gait as the plan file keeps it (leg odometry reads its timing)."""
    import dataclasses

    return dataclasses.asdict(wb.walk.gait) if wb.walk is not None and wb.walk.gait is not None else None
