"""Plan files: what ``blendwalk plan`` writes and ``dry-run``/``execute``/``render`` read (npz, versioned)."""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import UserError

__all__ = ["PlanFile", "save_plan", "load_plan", "PLAN_SCHEMA"]

PLAN_SCHEMA = 1


@dataclass(frozen=True)
class PlanFile:
    robot: str  # robot TOML path
    scene: str  # scene TOML path
    joint_names: tuple[str, ...]
    times_s: np.ndarray
    q_rad: np.ndarray
    summary: dict[str, Any]


def save_plan(path: Path, plan: PlanFile) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, schema=PLAN_SCHEMA, robot=plan.robot, scene=plan.scene, joint_names=np.array(plan.joint_names),
             times_s=plan.times_s, q_rad=plan.q_rad, summary=json.dumps(plan.summary))
    tmp.replace(path)
    return path


def load_plan(path: Path) -> PlanFile:
    if not path.is_file():
        raise UserError(f"{path}: no such plan file")
    try:
        with np.load(path, allow_pickle=False) as z:
            schema = int(z["schema"])
            if schema != PLAN_SCHEMA:
                raise UserError(f"{path}: plan schema {schema}; this version reads {PLAN_SCHEMA} (re-run 'blendwalk plan')")
            plan = PlanFile(str(z["robot"]), str(z["scene"]), tuple(str(n) for n in z["joint_names"]), z["times_s"],
                            z["q_rad"], json.loads(str(z["summary"])))
    except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
        raise UserError(f"{path}: not a blendwalk plan file ({exc})") from None
    if plan.q_rad.shape != (len(plan.times_s), len(plan.joint_names)) or not np.all(np.isfinite(plan.q_rad)):
        raise UserError(f"{path}: inconsistent plan (q is {plan.q_rad.shape} for {len(plan.times_s)} samples and "
                        f"{len(plan.joint_names)} joints, or holds NaN)")
    return plan
