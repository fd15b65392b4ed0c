"""Feed-forward for soft position servos: the goals that make each servo hold its planned angle under its load.

A Dynamixel in position mode is a spring: its motor gives ``kp · (goal - angle)`` (the P gain, e-manual
"Position PID Gain"), less the back-EMF's ``b · ω`` and the D gain's ``kv · ω``. Streamed the planned angles
as goals, every loaded joint sags until the spring carries its load: at the XM430-W350's default P gain
(18.9 N·m/rad) a stance knee holding 1.9 N·m sits 0.1 rad below its plan, and the swing leg lags its plan by
the back-EMF's time constant (b / kp, about 45 ms). The walk then lands every step 1-2 cm short (DESIGN 6c;
BENCHMARKS.md, session 11): open loop, the robot ends 4-19 cm from where its action was planned.

This module computes, for every sample of a phase, the torque each joint must give to carry out the
planned motion — whole-body inverse dynamics (MuJoCo's ``mj_inverse`` on the robot's body as the physics
twin builds it from the URDF and the servos' e-manual figures: rotors through the gear, back-EMF, gear
viscosity), the floor's reaction shared between the soles that are down by where the motion's ZMP lies —
and streams ``goal = q + share · (tau + kv · qd) / kp`` instead of ``q``: the servo's spring then carries the
load at the planned angle. ``kp`` and ``kv`` come from the gains each servo reports on the bus (its control
table), so a servo set softer or stiffer than the default is compensated for what it is.

:data:`COMPENSATION_SHARE` is 1, as the model says; measured in the twin (BENCHMARKS.md, session 11), the
light-switch walk open loop drifts 9 / 3 / 4 mm at kp 14 / 18.9 / 25 N·m/rad with all of it, 18 / 8 / 3 mm with
0.7 of it, and 187 / 51 / 41 mm without. Only the legs are fed forward (:func:`leg_joints`): they carry the body
and set where it stands; the arms' own sag is small and the action's closed loop plans around the stance as
measured.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.ndimage import gaussian_filter1d

import planner
import sim
from drivers import DynamixelBus, Item
from planner.model.drive import GRAVITY_M_S2

from .config import RobotConfig

__all__ = ["COMPENSATION_SHARE", "ServoStiffness", "servo_stiffness", "read_stiffness", "holding_torques",
           "compensated_goals", "support_shares", "leg_joints", "soles_down", "sole_positions"]

COMPENSATION_SHARE = 1.0  # of the inverse dynamics' torque over kp: all of it (see the module's text)
FOOT_DOWN_M = 1e-6  # a sole at most this far above its floor carries load (a planned sole is flat on it)
FLOOR_STEP_M = 0.005  # soles whose lowest heights differ by less stand on one floor, each at its own height
SMOOTHING_S = 0.02  # the offset is smoothed over this (a Gaussian's sigma): the accelerations are differences
VELOCITY_SHARE = 0.97  # of a servo's velocity limit, the most the goals may move
DOUBLE_SUPPORT_S = 0.1  # a stop's double support, when the motion has no full one to measure


@dataclass(frozen=True)
class ServoStiffness:
    """Per joint (the robot's order): the position controller's stiffness and damping as its gains set them;
    ``known`` is False where the servo's gains could not be read (no feed-forward on that joint)."""

    kp_nm_per_rad: np.ndarray
    kv_nm_s_per_rad: np.ndarray
    known: np.ndarray


def servo_stiffness(cfg: RobotConfig, gains: Mapping[int, Mapping[Item, int]]) -> ServoStiffness:
    """The stiffness of every joint's servo from its gains as read from its control table (``gains``: servo id ->
    item -> value; X series: Position P and D Gain; AX series: CW Compliance Slope and Torque Limit), with the
    e-manual's controller (:mod:`sim.motors`)."""
    names = cfg.robot.joint_names
    kp, kv, known = np.zeros(len(names)), np.zeros(len(names)), np.zeros(len(names), dtype=bool)
    for j, name in enumerate(names):
        spec = cfg.servo_map.by_joint(name)
        motor = sim.motor_spec(spec.model.name)
        g = gains.get(spec.id, {})
        rad = spec.model.rad_per_tick
        if motor.controller == "pid" and Item.POSITION_P_GAIN in g:
            kp[j], kv[j], _ = sim.x_series_gains(g[Item.POSITION_P_GAIN], g.get(Item.POSITION_D_GAIN, 0),
                                                 sim.X_PWM_FULL_SCALE, motor, rad)
        elif motor.controller == "compliance" and Item.CW_COMPLIANCE_SLOPE in g:
            kp[j], kv[j], _ = sim.compliance_gains(g[Item.CW_COMPLIANCE_SLOPE], g.get(Item.TORQUE_LIMIT, 1023),
                                                   motor, rad)
        known[j] = kp[j] > 0.0
    return ServoStiffness(kp, kv, known)


def read_stiffness(bus: DynamixelBus, cfg: RobotConfig) -> ServoStiffness:
    """:func:`servo_stiffness` from the gains the servos on ``bus`` report now."""
    gains: dict[int, dict[Item, int]] = {}
    for spec in cfg.servo_map.servos:
        table = bus.table(spec.id)
        items = [i for i in (Item.POSITION_P_GAIN, Item.POSITION_D_GAIN, Item.CW_COMPLIANCE_SLOPE, Item.TORQUE_LIMIT)
                 if table.has(i)]
        gains[spec.id] = {i: bus.read(spec.id, i) for i in items}
    return servo_stiffness(cfg, gains)


_BODIES: dict[int, tuple[RobotConfig, sim.BodyModel]] = {}  # id(cfg) -> (cfg, its body): built once per process


def _body(cfg: RobotConfig) -> sim.BodyModel:
    """The robot's body alone (no scene), its servos' torque on: the back-EMF is part of every joint's damping."""
    kept = _BODIES.get(id(cfg))
    if kept is not None and kept[0] is cfg:
        return kept[1]
    motors = {s.joint: sim.motor_spec(s.model.name) for s in cfg.servo_map.servos}
    body = sim.build_body(cfg.robot, motors, None)
    m = body.model
    for j, name in enumerate(body.joint_names):
        motor = motors[name]
        m.dof_damping[body.dof_adr[j]] = motor.damping_nm_s_rad + motor.back_emf_damping_nm_s_rad
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT) | int(mujoco.mjtDisableBit.mjDSBL_FRICTIONLOSS)
    _BODIES[id(cfg)] = (cfg, body)
    return body


def soles_down(z_m: np.ndarray) -> np.ndarray:
    """(N, n_legs) bool: each sole at its floor, from its heights ``z_m`` (N, n_legs) over a motion. A sole's floor
    is the lowest it goes (a stand-up's soles stay where they were measured to be, a hair apart in height)."""
    z = np.asarray(z_m, dtype=float)
    if z.size == 0:
        return np.zeros(z.shape, dtype=bool)
    floor = np.where(z.min(axis=0) <= z.min() + FLOOR_STEP_M, z.min(axis=0), z.min())
    return np.asarray(z <= floor + FOOT_DOWN_M)


def sole_positions(robot: planner.Robot, q: np.ndarray, root_in_world: np.ndarray) -> np.ndarray:
    """(N, n_legs, 3) where each leg's sole is over the motion ``q`` with its root at ``root_in_world``."""
    links = [leg.sole_link for leg in robot.legs.values()]
    return np.array([robot.tree.fk(qk, root)[links, :3, 3] for qk, root in zip(q, root_in_world, strict=True)]
                    ).reshape(len(q), len(links), 3)


def support_shares(robot: planner.Robot, t_s: np.ndarray, q: np.ndarray, root_in_world: np.ndarray) -> np.ndarray:
    """(N, n_legs) the share of the floor's reaction on each sole: none on a sole more than :data:`FOOT_DOWN_M`
    above its floor (the lowest it goes in the motion).
    With two soles down: a sole that has just landed takes the load over the double support as a walking
    pattern's ZMP moves onto it (a smoothstep from its landing to the other sole's lift-off; when the other
    does not lift, over the walk's typical double support, to its share by where the ZMP of the motion's centre
    of mass lies between them); otherwise, by that ZMP (cart-table)."""
    legs = list(robot.legs.values())
    n = len(t_s)
    if not legs:
        return np.zeros((n, 0))
    soles = sole_positions(robot, q, root_in_world)
    down = soles_down(soles[:, :, 2])
    shares = down.astype(float)
    if len(legs) != 2 or n < 3:
        return shares
    com = np.array([robot.center_of_mass(qk, root) for qk, root in zip(q, root_in_world, strict=True)])
    acc = np.gradient(np.gradient(com[:, :2], t_s, axis=0), t_s, axis=0)
    zmp = com[:, :2] - (com[:, 2:3] / GRAVITY_M_S2) * acc
    a, b = soles[:, 0, :2], soles[:, 1, :2]
    d = a - b
    u = np.clip(np.einsum("ni,ni->n", zmp - b, d) / np.maximum(np.einsum("ni,ni->n", d, d), 1e-12), 0.0, 1.0)
    static = np.column_stack([u, 1.0 - u])
    both: np.ndarray = np.asarray(down.all(axis=1))
    shares[both] = static[both]
    # the runs of double support, and which of them follow a landing and end with the other sole's lift-off
    edges = np.flatnonzero(np.diff(np.concatenate([[0], both.astype(int), [0]])))
    runs = [(int(s0), int(e)) for s0, e in zip(edges[::2], edges[1::2], strict=True)]
    landed = {r: int(np.flatnonzero(~down[r[0] - 1])[0]) for r in runs if r[0] > 0 and not bool(both[r[0] - 1])}
    lifted = {r for r in landed if r[1] < n and down[r[1], landed[r]] and not down[r[1], 1 - landed[r]]}
    full = [int(e - s0) for (s0, e) in lifted]
    typical = float(np.median(full)) if full else DOUBLE_SUPPORT_S / max(float(np.median(np.diff(t_s))), 1e-9)
    for (s0, e), foot in landed.items():
        length = float(e - s0) if (s0, e) in lifted else typical
        ks = np.arange(s0, e)
        ramp = np.clip((ks - s0) / max(length, 1.0), 0.0, 1.0)
        ramp = ramp * ramp * (3.0 - 2.0 * ramp)
        target = 1.0 if (s0, e) in lifted else static[ks, foot]
        shares[ks, foot] = ramp * target
        shares[ks, 1 - foot] = 1.0 - shares[ks, foot]
    return shares


def holding_torques(cfg: RobotConfig, t_s: np.ndarray, q: np.ndarray, root_in_world: np.ndarray) -> np.ndarray:
    """(N, n_q) the torque (N·m, the robot's joint order) each joint's motor gives to carry out the motion: whole-body
    inverse dynamics (back-EMF and gear viscosity included), less what the floor takes through the soles that are
    down (:func:`support_shares`); velocities and accelerations are the motion's central differences."""
    robot = cfg.robot
    body = _body(cfg)
    m = body.model
    d = mujoco.MjData(m)
    n = len(t_s)
    out = np.zeros((n, robot.tree.n_q))
    if n < 3:
        return out
    qpos = np.zeros((n, m.nq))
    for k in range(n):
        body.place(d, q[k], root_in_world[k])
        qpos[k] = d.qpos
    qvel = np.zeros((n, m.nv))
    for k in range(n):
        k0, k1 = max(k - 1, 0), min(k + 1, n - 1)
        mujoco.mj_differentiatePos(m, qvel[k], float(t_s[k1] - t_s[k0]), qpos[k0], qpos[k1])
    qacc = np.gradient(qvel, t_s, axis=0)
    shares = support_shares(robot, t_s, q, root_in_world) if body.free_base else np.zeros((n, 0))
    feet = [body.body_of_link[robot.tree.link_names[leg.sole_link]] for leg in robot.legs.values()]
    col = {name: i for i, name in enumerate(body.joint_names)}
    to_robot = np.array([col[name] for name in robot.joint_names])
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    for k in range(n):
        d.qpos[:], d.qvel[:], d.qacc[:] = qpos[k], qvel[k], qacc[k]
        mujoco.mj_inverse(m, d)
        f = d.qfrc_inverse.copy()
        if body.free_base and shares[k].sum() > 0.0:
            # the floor gives the root's six rows; each sole's wrench, least squares weighted by its share
            jacs = []
            for fb in feet:
                mujoco.mj_jac(m, d, jp, jr, d.xpos[fb], fb)
                jacs.append(np.vstack([jp, jr]))
            A = np.hstack([J[:, :6].T for J in jacs])
            w = np.repeat(shares[k], 6) + 1e-6 * (np.repeat(shares[k], 6) > 0)
            Aw = A * w
            wrench = w * (A.T @ np.linalg.lstsq(Aw @ A.T, f[:6], rcond=None)[0])
            f -= sum(J.T @ wrench[6 * i:6 * i + 6] for i, J in enumerate(jacs))
        out[k] = f[body.dof_adr][to_robot]
    return out


def _rate_limited(t_s: np.ndarray, goals: np.ndarray, max_rad_s: np.ndarray) -> np.ndarray:
    """``goals`` (N, n) moved as little as possible, sample by sample, so that no joint's goal changes faster than
    its bound: where the feed-forward would need more, it catches up as soon as it can."""
    out = goals.copy()
    dt = np.diff(t_s)
    for k in range(1, len(t_s)):
        step = max_rad_s * dt[k - 1]
        out[k] = np.clip(goals[k], out[k - 1] - step, out[k - 1] + step)
    return out


def leg_joints(robot: planner.Robot) -> tuple[str, ...]:
    """The joints of the robot's legs: those :func:`compensated_goals` feeds forward by default."""
    return tuple(j for leg in robot.legs.values() for j in leg.joint_names)


def compensated_goals(cfg: RobotConfig, stiffness: ServoStiffness, t_s: np.ndarray, q: np.ndarray,
                      root_in_world: np.ndarray, share: float = COMPENSATION_SHARE,
                      joints: Sequence[str] | None = None) -> np.ndarray:
    """The goals to stream for the motion ``q`` (N, n_q): ``q + share · (tau + kv · qd) / kp`` on the joints of
    ``joints`` (default: the legs, :func:`leg_joints`) whose stiffness is known, the offset smoothed over
    :data:`SMOOTHING_S`, within each servo's position limits and never faster than :data:`VELOCITY_SHARE` of its
    velocity limit (nor than the motion itself where it is faster), so that the servo mapping has nothing to
    stretch."""
    q = np.asarray(q, dtype=float)
    t_s = np.asarray(t_s, dtype=float)
    names = cfg.robot.joint_names
    if len(t_s) < 3:
        return q.copy()
    tau = holding_torques(cfg, t_s, q, root_in_world)
    qd = np.gradient(q, t_s, axis=0)
    chosen = leg_joints(cfg.robot) if joints is None else tuple(joints)
    use = stiffness.known & np.isin(np.array(names), np.array(chosen, dtype=object))
    kp = np.where(use, stiffness.kp_nm_per_rad, 1.0)
    offset = np.where(use, share * (tau + stiffness.kv_nm_s_per_rad * qd) / kp, 0.0)
    goals = q + gaussian_filter1d(offset, SMOOTHING_S / float(np.median(np.diff(t_s))), axis=0, mode="nearest",
                                  truncate=3.0)
    specs = [cfg.servo_map.by_joint(name) for name in names]
    lower = np.array([s.min_position_rad for s in specs])
    upper = np.array([s.max_position_rad for s in specs])
    goals = np.clip(goals, lower, upper)
    planned_speed = np.abs(np.diff(q, axis=0)) / np.diff(t_s)[:, None]
    bound = np.maximum(VELOCITY_SHARE * np.array([s.max_velocity_rad_s for s in specs]), planned_speed.max(axis=0))
    return np.clip(_rate_limited(t_s, goals, bound), lower, upper)
