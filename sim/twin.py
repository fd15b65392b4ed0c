"""The physics twin: the simulated bus's servos drive a MuJoCo body, and read their present values from it.

:class:`PhysicsTwin` is attached to a :class:`sim.SimBus` (``SimBus(..., body=twin)``).
Whenever the bus runs its servos' control loops up to a time, the twin steps the body in
1 ms steps. Each servo's firmware (goal, profile, gains, PWM limit and torque, read from
its control table) sets its joint's MuJoCo position actuator and damping as
:mod:`sim.motors` describes, so the controller and the motor run inside MuJoCo's step;
only a servo whose firmware profile is on (Profile Velocity > 0) has its desired position
advanced in Python every millisecond. Then each servo's present position, velocity,
current and PWM are the joint's. The same driver code, byte for byte, runs against it.

It records what the body did (:class:`TwinTrace`, every :data:`RECORD_PERIOD_S`): the
root and link poses, joint angles and goals, motor torques and duties, the feet's floor
contacts, the IMU, and every contact between the robot and the scene
(:class:`ContactEvent`, looked at every :data:`CONTACT_PERIOD_S`), the floor under the
feet excepted.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import mujoco
import numpy as np

from drivers.control_table import control_table

from .body import FLOOR, ROBOT, BodyModel
from .motors import compliance_gains, motor_spec, x_series_gains
from .servo import FirmwareState, SimServo

__all__ = ["TwinServo", "PhysicsTwin", "TwinTrace", "ContactEvent", "ImuReading", "RECORD_PERIOD_S",
           "CONTACT_PERIOD_S"]

RECORD_PERIOD_S = 0.01
CONTACT_PERIOD_S = 0.005
_CONTACT_GAP_S = 0.03  # touches of the same pair closer than this are one contact event


@dataclass(frozen=True)
class TwinServo:
    """How one servo drives one joint: ``q_rad = direction · (tick - centre - zero_offset) · rad_per_tick``."""

    servo_id: int
    joint: str
    model: str
    zero_offset_ticks: int = 0
    direction: int = 1


class ImuReading(NamedTuple):
    orientation_wxyz: np.ndarray
    gyro_rad_s: np.ndarray
    accelerometer_m_s2: np.ndarray


@dataclass
class ContactEvent:
    """A contact between a robot link and something in the scene, from its first to its last touch."""

    link: str
    other: str  # an obstacle's name, or "floor"
    start_s: float
    end_s: float
    max_depth_m: float
    max_force_n: float
    target: bool  # ``other`` is the target's own surface (the switch, the cup)

    def as_dict(self) -> dict[str, object]:
        return {"link": self.link, "other": self.other, "start_s": round(self.start_s, 4),
                "end_s": round(self.end_s, 4), "max_depth_mm": round(self.max_depth_m * 1e3, 2),
                "max_force_n": round(self.max_force_n, 3), "target": self.target}


@dataclass
class TwinTrace:
    """What the body did, sampled every RECORD_PERIOD_S; times from the start of the twin."""

    joint_names: tuple[str, ...]
    body_names: tuple[str, ...]
    t_s: list[float] = field(default_factory=list)
    root_in_world: list[np.ndarray] = field(default_factory=list)  # (4, 4) each
    q_rad: list[np.ndarray] = field(default_factory=list)
    goal_rad: list[np.ndarray] = field(default_factory=list)
    torque_nm: list[np.ndarray] = field(default_factory=list)
    duty: list[np.ndarray] = field(default_factory=list)
    body_pos: list[np.ndarray] = field(default_factory=list)  # (n_bodies, 3)
    body_quat: list[np.ndarray] = field(default_factory=list)  # (n_bodies, 4) wxyz
    feet_on_floor: list[np.ndarray] = field(default_factory=list)  # (n_feet,) bool
    imu_gyro: list[np.ndarray] = field(default_factory=list)
    contacts: list[ContactEvent] = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        """The samples as stacked arrays (t_s, root_in_world, q_rad, goal_rad, torque_nm, duty, body_pos,
        body_quat, feet_on_floor, imu_gyro)."""
        keys = ("t_s", "root_in_world", "q_rad", "goal_rad", "torque_nm", "duty", "body_pos", "body_quat",
                "feet_on_floor", "imu_gyro")
        return {k: np.asarray(getattr(self, k)) for k in keys}


class PhysicsTwin:
    """A MuJoCo body driven by simulated servos; attach it to a SimBus with ``SimBus(..., body=twin)``."""

    def __init__(self, body: BodyModel, servos: Sequence[TwinServo], q0_rad: np.ndarray,
                 root_in_world: np.ndarray, held_until_torque: bool = False) -> None:
        """``held_until_torque``: the body stays where it was put until a servo's torque first comes on (as a
        person holds a robot at power-up); otherwise it falls limp from the start, as a robot does."""
        joints = {s.joint: s for s in servos}
        missing = [j for j in body.joint_names if j not in joints]
        if missing:
            raise ValueError(f"no servo drives joint(s) {', '.join(missing)} of the body")
        self.body = body
        self.model = body.model
        self.data = mujoco.MjData(self.model)
        ordered = [joints[j] for j in body.joint_names]
        self.servo_ids = np.array([s.servo_id for s in ordered])
        tables = [control_table(s.model) for s in ordered]
        self.motors = [motor_spec(s.model) for s in ordered]
        self.rad_per_tick = np.array([2 * math.pi / t.position_resolution if t.position_resolution == 4096
                                      else math.radians(300.0) / 1024 for t in tables])
        self.centre = np.array([t.position_resolution / 2 for t in tables])
        self.zero = np.array([s.zero_offset_ticks for s in ordered], dtype=float)
        self.direction = np.array([s.direction for s in ordered], dtype=float)
        self.back_emf = np.array([m.back_emf_damping_nm_s_rad for m in self.motors])
        self.viscous = np.array([m.damping_nm_s_rad for m in self.motors])
        self.kt = np.array([m.torque_constant_nm_a for m in self.motors])
        dt = self.model.opt.timestep
        self.record_every = max(1, round(RECORD_PERIOD_S / dt))
        self.contact_every = max(1, round(CONTACT_PERIOD_S / dt))
        self.trace = TwinTrace(body.joint_names, tuple(self.model.body(b).name for b in range(self.model.nbody)))
        self.time_s = 0.0
        self.steps = 0
        self.held = held_until_torque
        self._open: dict[tuple[str, str], ContactEvent] = {}
        self._feet_on_floor = np.zeros(len(body.foot_links), dtype=bool)
        n = len(ordered)
        self._epochs = [-1] * n
        self._fw: list[FirmwareState | None] = [None] * n
        self._on = np.zeros(n, dtype=bool)
        self._goal = np.zeros(n)
        self._vmax = np.full(n, math.inf)
        self._amax = np.full(n, math.inf)
        self._force_limit = np.ones(n)
        self._profile_pos = np.zeros(n)
        self._profile_vel = np.zeros(n)
        body.place(self.data, np.asarray(q0_rad, dtype=float), root_in_world)
        self._profile_pos[:] = self.present_ticks()
        self._goal[:] = self._profile_pos
        self._apply_servo_settings(np.zeros(n), np.zeros(n), np.ones(n))

    # -- units ---------------------------------------------------------------------------------------
    def present_ticks(self) -> np.ndarray:
        q = self.data.qpos[self.body.qpos_adr]
        return self.centre + self.zero + self.direction * q / self.rad_per_tick

    def ticks_to_rad(self, ticks: np.ndarray) -> np.ndarray:
        return self.direction * (ticks - self.centre - self.zero) * self.rad_per_tick

    def motor_torque_nm(self) -> np.ndarray:
        """Each motor's output torque on its joint now: the controller's (actuator) minus the back-EMF's."""
        qd = self.data.qvel[self.body.dof_adr]
        emf = np.where(self._on, self.back_emf, 0.0)
        return self.data.actuator_force[self.body.actuator_id] - emf * qd

    def duty(self) -> np.ndarray:
        """Each controller's duty in [-1, 1] (the actuator's force over its full-duty force)."""
        full = np.array([m.stall_torque_nm for m in self.motors])
        return self.direction * self.data.actuator_force[self.body.actuator_id] / full

    # -- coupling --------------------------------------------------------------------------------------
    def sync_servos(self, servos: Mapping[int, SimServo]) -> None:
        """Put every servo's present position where its joint is (at the start: the body is the truth)."""
        ticks = self.present_ticks()
        for k, dxl_id in enumerate(self.servo_ids):
            s = servos[int(dxl_id)]
            s.set_from_body(float(ticks[k]), 0.0, 0.0)
            s.profile_position = float(ticks[k])

    def _apply_servo_settings(self, kp: np.ndarray, kv: np.ndarray, force_limit: np.ndarray) -> None:
        m, act, dof = self.model, self.body.actuator_id, self.body.dof_adr
        m.actuator_gainprm[act, 0] = kp
        m.actuator_biasprm[act, 0] = 0.0
        m.actuator_biasprm[act, 1] = -kp
        m.actuator_biasprm[act, 2] = -kv
        m.actuator_forcerange[act, 0] = -force_limit
        m.actuator_forcerange[act, 1] = force_limit
        m.actuator_forcelimited[act] = 1
        m.actuator_ctrllimited[act] = 0
        m.actuator_gaintype[act] = mujoco.mjtGain.mjGAIN_FIXED
        m.actuator_biastype[act] = mujoco.mjtBias.mjBIAS_AFFINE
        m.dof_damping[dof] = self.viscous + np.where(self._on, self.back_emf, 0.0)

    def _read_firmware(self, servos: Mapping[int, SimServo]) -> None:
        """Each servo's firmware settings, re-read only after a write that may change them; goals every time."""
        changed = False
        for k, dxl_id in enumerate(self.servo_ids):
            s = servos[int(dxl_id)]
            if s.settings_epoch != self._epochs[k] or self._fw[k] is None:
                self._fw[k] = s.firmware()
                self._epochs[k] = s.settings_epoch
                changed = True
            self._goal[k] = s.goal_ticks()
        if not changed:
            return
        fw = [f for f in self._fw if f is not None]
        on = np.array([f.torque_on for f in fw])
        started = on & ~self._on  # torque just came on: the profile starts where the shaft is
        if started.any():
            present = self.present_ticks()
            self._profile_pos[started] = present[started]
            self._profile_vel[started] = 0.0
        self._on = on
        self._vmax = np.array([f.profile_velocity_ticks_s for f in fw])
        self._amax = np.array([f.profile_acceleration_ticks_s2 for f in fw])
        gains = [x_series_gains(f.gain_a, f.gain_c, f.gain_d, m, r) if m.controller == "pid"
                 else compliance_gains(f.gain_b, f.gain_d, m, r)
                 for f, m, r in zip(fw, self.motors, self.rad_per_tick, strict=True)]
        kp, kv, force = (np.array(col) for col in zip(*gains, strict=True))
        self._force_limit = force
        self._apply_servo_settings(np.where(on, kp, 0.0), np.where(on, kv, 0.0), force)

    def advance(self, servos: Mapping[int, SimServo], n_steps: int, dt_s: float) -> None:
        """Run ``n_steps`` control periods of ``dt_s``; then publish the present values to the servos."""
        if n_steps <= 0:
            return
        self._read_firmware(servos)
        m, d = self.model, self.data
        if self.held and not self._on.any():  # held by hand: time passes, the body does not move
            self.time_s += n_steps * dt_s
            self.steps += n_steps
            return
        self.held = False
        act = self.body.actuator_id
        profiled = np.isfinite(self._vmax) & self._on
        if not profiled.any():
            self._profile_pos[:] = self._goal
            self._profile_vel[:] = 0.0
            d.ctrl[act] = self.ticks_to_rad(self._goal)
        left = n_steps
        while left > 0:
            if profiled.any():  # the firmware's profile moves the desired position every control period
                d.ctrl[act] = self.ticks_to_rad(self._profile(dt_s))
                chunk = 1
            else:
                chunk = min(left, self.contact_every - self.steps % self.contact_every,
                            self.record_every - self.steps % self.record_every)
            mujoco.mj_step(m, d, nstep=chunk)
            self.steps += chunk
            self.time_s += chunk * dt_s
            left -= chunk
            if self.steps % self.contact_every == 0:
                self._look_at_contacts()
            if self.steps % self.record_every == 0:
                self._record()
        ticks = self.present_ticks()
        vel = self.direction * d.qvel[self.body.dof_adr] / self.rad_per_tick
        torque = self.direction * self.motor_torque_nm()
        duty = self.duty()
        for k, dxl_id in enumerate(self.servo_ids):
            s = servos[int(dxl_id)]
            s.set_from_body(float(ticks[k]), float(vel[k]), float(duty[k]))
            s.profile_position = float(self._profile_pos[k])
            s.heat(n_steps * dt_s, float(torque[k] / self.kt[k] * 1000.0))

    def _profile(self, dt: float) -> np.ndarray:
        """The firmware's profile (e-manual "Profile Velocity"): a step where it is off, a rectangular profile
        with only a velocity, a trapezoid with both; returns the desired positions (ticks)."""
        vmax, amax = self._vmax, self._amax
        goal, pos, vel = self._goal, self._profile_pos, self._profile_vel
        step = ~np.isfinite(vmax)
        err = goal - pos
        direction = np.sign(err)
        finite_a = np.isfinite(amax)
        a = np.where(finite_a, amax, 1.0)
        stop = np.where(finite_a, vel * vel / (2.0 * a), 0.0)
        braking = (np.abs(err) <= stop) & (vel * direction > 0)
        target_v = np.where(braking, 0.0, direction * np.where(step, 0.0, vmax))
        dv = np.where(finite_a, np.clip(target_v - vel, -a * dt, a * dt), target_v - vel)
        new_v = vel + dv
        new_p = pos + new_v * dt
        passed = (goal - new_p) * direction <= 0
        new_p = np.where(passed | step, goal, new_p)
        new_v = np.where(passed | step, 0.0, new_v)
        self._profile_pos, self._profile_vel = new_p, new_v
        return new_p

    # -- what the body did ----------------------------------------------------------------------------
    def imu(self) -> ImuReading:
        b = self.body
        return ImuReading(b.sensor(self.data, "imu_orientation"), b.sensor(self.data, "imu_gyro"),
                          b.sensor(self.data, "imu_accelerometer"))

    def root_in_world(self) -> np.ndarray:
        T = np.eye(4)
        r = self.body.root_body
        T[:3, :3] = self.data.xmat[r].reshape(3, 3)
        T[:3, 3] = self.data.xpos[r]
        return T

    def link_pose(self, link: str) -> np.ndarray:
        b = self.body.body_of_link[link]
        T = np.eye(4)
        T[:3, :3] = self.data.xmat[b].reshape(3, 3)
        T[:3, 3] = self.data.xpos[b]
        return T

    def _look_at_contacts(self) -> None:
        d, b = self.data, self.body
        n = d.ncon
        self._feet_on_floor[:] = False
        if n == 0:
            self._close_stale()
            return
        geoms = d.contact.geom[:n]
        owner_a, owner_b = b.geom_owner[geoms[:, 0]], b.geom_owner[geoms[:, 1]]
        force = np.zeros(6)
        touching: set[tuple[str, str]] = set()
        for i in range(n):
            oa, ob = owner_a[i], owner_b[i]
            if (oa == ROBOT) == (ob == ROBOT):
                continue  # robot-robot (crossing legs) or world-world
            robot_geom, other = (geoms[i, 0], ob) if oa == ROBOT else (geoms[i, 1], oa)
            link = str(b.geom_link[robot_geom])
            if other == FLOOR and link in b.foot_links:
                self._feet_on_floor[b.foot_links.index(link)] = True
                continue
            depth = max(0.0, -float(d.contact.dist[i]))
            mujoco.mj_contactForce(self.model, d, i, force)
            key = (link, str(other))
            touching.add(key)
            ev = self._open.get(key)
            if ev is None or self.time_s - ev.end_s > _CONTACT_GAP_S:
                ev = ContactEvent(link, str(other), self.time_s, self.time_s, depth, abs(float(force[0])),
                                  str(other) in b.target_obstacles)
                self._open[key] = ev
                self.trace.contacts.append(ev)
            ev.end_s = self.time_s
            ev.max_depth_m = max(ev.max_depth_m, depth)
            ev.max_force_n = max(ev.max_force_n, abs(float(force[0])))
        self._close_stale(touching)

    def _close_stale(self, touching: set[tuple[str, str]] | None = None) -> None:
        for key in [k for k, ev in self._open.items()
                    if (touching is None or k not in touching) and self.time_s - ev.end_s > _CONTACT_GAP_S]:
            del self._open[key]

    def _record(self) -> None:
        d, tr = self.data, self.trace
        tr.t_s.append(self.time_s)
        tr.root_in_world.append(self.root_in_world())
        tr.q_rad.append(d.qpos[self.body.qpos_adr].copy())
        tr.goal_rad.append(self.ticks_to_rad(self._goal))
        tr.torque_nm.append(self.motor_torque_nm())
        tr.duty.append(self.duty())
        tr.body_pos.append(d.xpos.copy())
        tr.body_quat.append(d.xquat.copy())
        tr.feet_on_floor.append(self._feet_on_floor.copy())
        tr.imu_gyro.append(self.body.sensor(d, "imu_gyro"))
