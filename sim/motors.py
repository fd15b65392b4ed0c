"""The servos' motors and firmware position controllers, per model, as the physics twin drives them.

Each model's figures come from its ROBOTIS e-manual page (specifications and control
table, https://emanual.robotis.com/docs/en/dxl/...), except where a comment says it is
an estimate and what it is anchored to.

The model of one servo, every control period (1 ms):

* the firmware's profile turns Goal Position into a desired position (a trapezoid from
  Profile Velocity / Profile Acceleration; with both 0, the goal itself: a step);
* its position controller turns the error into PWM. X series (e-manual, "Position PID
  Gain"): ``pwm = KPP·e + KPD·de/dt`` with ``KPP = P(TBL)/128``, ``KPD = D(TBL)/16``, ``e``
  in encoder pulses, the derivative taken per 1 ms control period (an assumption: the
  e-manual gives no time unit), clipped to ±PWM Limit (885 = 100 % duty). The I gain and
  the feedforward gains (all 0 by default) are not modelled. AX series: its compliance
  slope read as a P gain reaching full duty at the slope (32 pulses by default); the
  margin and the punch are not modelled;
* the DC motor: ``tau = tau_stall · duty - (tau_stall / omega_no_load) · omega`` (the
  speed-torque line at the rated voltage; the back-EMF is its slope). The duty term is
  clipped (±tau_stall at full duty), the back-EMF term is not: a motor driven against its
  turning direction gives more than its stall torque, as a real DC motor does (up to its
  current limit, not modelled);
* gear and rotor, as MuJoCo joint properties: the rotor's inertia through the gear
  (``armature``), Coulomb gear friction (``frictionloss``) and a little viscous friction
  (``damping``).

In MuJoCo this is exactly a position actuator (``kp``, ``kv``, force range ±tau_stall ·
PWM limit / 885) on a joint whose damping is the back-EMF's while the torque is on, so
the whole servo runs inside MuJoCo's step.

Anchor: MuJoCo Menagerie's ROBOTIS OP3 (XM430-W350 joints) uses position actuators with
kp 21.1 N·m/rad and ±5 N·m, joint damping 1.084, armature 0.045 kg·m², frictionloss 0.03.
Here the XM430-W350 at its default P gain (800) has kp = 6.25 / 885 · 4.1 N·m per pulse =
18.9 N·m/rad, back-EMF damping 0.85 N·m·s/rad, and the armature and frictionloss of that
model; the smaller servos' are scaled by (gear ratio)² and by stall torque.

Not modelled: backlash (0.25° on the XM430), encoder quantisation, the controller's
integral and feedforward terms, voltage sag, the motor's electrical time constant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["MotorSpec", "MOTORS", "motor_spec", "RPM", "CONTROL_PERIOD_S", "X_PWM_FULL_SCALE",
           "x_series_gains", "compliance_gains"]

RPM = 2.0 * math.pi / 60.0
CONTROL_PERIOD_S = 0.001  # the firmware's control loop
X_PWM_FULL_SCALE = 885.0  # PWM units at 100 % duty (0.113 % a unit)
_XM430_ARMATURE = 0.045  # kg·m², MuJoCo Menagerie OP3 (XM430-W350, gear 353.5:1)
_XM430_FRICTIONLOSS = 0.03  # N·m, same source


@dataclass(frozen=True)
class MotorSpec:
    """One servo model's motor, gear and controller, at its rated voltage."""

    model: str
    voltage_v: float
    stall_torque_nm: float
    no_load_speed_rad_s: float
    stall_current_a: float
    gear_ratio: float
    armature_kg_m2: float
    frictionloss_nm: float
    damping_nm_s_rad: float
    controller: str  # "pid" (X series) or "compliance" (AX series)
    source: str

    @property
    def back_emf_damping_nm_s_rad(self) -> float:
        """Slope of the speed-torque line: the damping the motor's back-EMF gives at full duty."""
        return self.stall_torque_nm / self.no_load_speed_rad_s

    @property
    def torque_constant_nm_a(self) -> float:
        return self.stall_torque_nm / self.stall_current_a

    def speed_at_torque_rad_s(self, torque_nm: float) -> float:
        """The highest speed the motor reaches while giving ``torque_nm`` at full duty (speed-torque line)."""
        share = min(max(abs(torque_nm) / self.stall_torque_nm, 0.0), 1.0)
        return self.no_load_speed_rad_s * (1.0 - share)


def _scaled(gear_ratio: float, stall_torque_nm: float) -> tuple[float, float]:
    """Armature and friction of a smaller servo, scaled from the XM430-W350's (an estimate)."""
    return (_XM430_ARMATURE * (gear_ratio / 353.5) ** 2, _XM430_FRICTIONLOSS * stall_torque_nm / 4.1)


MOTORS: dict[str, MotorSpec] = {
    "XM430-W350": MotorSpec("XM430-W350", 12.0, 4.1, 46 * RPM, 2.3, 353.5, _XM430_ARMATURE, _XM430_FRICTIONLOSS,
                            0.05, "pid", "e-manual XM430-W350: 4.1 N·m at 12 V and 2.3 A, 46 rev/min, 353.5:1; "
                            "armature and friction from MuJoCo Menagerie's OP3"),
    "XL430-W250": MotorSpec("XL430-W250", 12.0, 1.5, 61 * RPM, 1.4, 258.5, *_scaled(258.5, 1.5), 0.02, "pid",
                            "e-manual XL430-W250: 1.5 N·m at 12 V and 1.4 A, 61 rev/min, 258.5:1; armature and "
                            "friction scaled from the XM430-W350 (estimate)"),
    "XL330-M288": MotorSpec("XL330-M288", 5.0, 0.52, 103 * RPM, 1.47, 288.4, *_scaled(288.4, 0.52), 0.01, "pid",
                            "e-manual XL330-M288: 0.52 N·m at 5 V and 1.47 A, 103 rev/min, 288.4:1; armature and "
                            "friction scaled from the XM430-W350 (estimate)"),
    "AX-12A": MotorSpec("AX-12A", 12.0, 1.5, 59 * RPM, 1.5, 254.0, *_scaled(254.0, 1.5), 0.02, "compliance",
                        "e-manual AX-12A: 1.5 N·m at 12 V and 1.5 A, 59 rev/min, 254:1; armature and friction "
                        "scaled from the XM430-W350 (estimate)"),
}


def motor_spec(model: str) -> MotorSpec:
    try:
        return MOTORS[model]
    except KeyError:
        raise KeyError(f"no motor model for {model!r}; known: {', '.join(MOTORS)}") from None


def x_series_gains(p_gain: float, d_gain: float, pwm_limit: float, spec: MotorSpec, rad_per_tick: float,
                   ) -> tuple[float, float, float]:
    """(kp N·m/rad, kv N·m·s/rad, force limit N·m) of the X-series position controller at these control-table
    gains: ``KPP = P/128`` and ``KPD = D/16`` PWM units per pulse (per pulse per ms), 885 units = full duty."""
    per_unit = spec.stall_torque_nm / X_PWM_FULL_SCALE  # N·m per PWM unit
    kp = p_gain / 128.0 * per_unit / rad_per_tick
    kv = d_gain / 16.0 * per_unit / rad_per_tick * CONTROL_PERIOD_S
    return kp, kv, spec.stall_torque_nm * min(max(pwm_limit, 0.0), X_PWM_FULL_SCALE) / X_PWM_FULL_SCALE


def compliance_gains(slope_ticks: float, torque_limit: float, spec: MotorSpec, rad_per_tick: float,
                     ) -> tuple[float, float, float]:
    """(kp, kv, force limit) of the AX series' compliance read as a P gain: full duty at ``slope_ticks``."""
    force = spec.stall_torque_nm * min(max(torque_limit, 0.0), 1023.0) / 1023.0
    return force / (max(slope_ticks, 1.0) * rad_per_tick), 0.0, force
