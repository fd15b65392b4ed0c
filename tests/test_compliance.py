"""The servos' sag fed forward: each servo's stiffness from the gains it reports, the floor's reaction shared
between the soles that are down, goals that stay within every servo's limits, and a body that holds its planned
posture closer than without."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from blendwalk.compliance import (
    COMPENSATION_SHARE,
    compensated_goals,
    holding_torques,
    leg_joints,
    servo_stiffness,
    support_shares,
)
from blendwalk.config import load_robot_config
from blendwalk.dryrun import dry_run_plan
from drivers import Item, control_table
from planner.locomotion.footsteps import footsteps_along
from planner.locomotion.gait import retime_steps
from planner.locomotion.walking_pattern import Gait, generate_walk, load_shares
from tests.conftest import crouch, hold


@pytest.fixture(scope="module")
def cfg():  # type: ignore[no-untyped-def]
    return load_robot_config("bw_humanoid")


def _stand(cfg, seconds: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
    m = hold(cfg.robot, crouch(cfg.robot), seconds)
    return m.times_s, m.q_rad, m.root_in_world


def _default_gains(cfg) -> dict[int, dict[Item, int]]:  # type: ignore[no-untyped-def]
    out = {}
    for s in cfg.servo_map.servos:
        table = control_table(s.model.name)
        out[s.id] = {i: table.entry(i).default for i in (Item.POSITION_P_GAIN, Item.POSITION_D_GAIN) if table.has(i)}
    return out


def test_the_stiffness_is_the_e_manuals_controller_at_the_reported_gains(cfg) -> None:  # type: ignore[no-untyped-def]
    stiff = servo_stiffness(cfg, _default_gains(cfg))
    knee = cfg.robot.joint_names.index("l_knee")
    assert stiff.known.all()
    # XM430-W350 at its default P gain (800): 800/128 PWM units per pulse, 4.1 N·m at 885 units, 4096 pulses a turn
    assert stiff.kp_nm_per_rad[knee] == pytest.approx(800 / 128 * 4.1 / 885 / (2 * math.pi / 4096), rel=1e-6)
    softer = servo_stiffness(cfg, {i: {Item.POSITION_P_GAIN: 400} for i in cfg.servo_map.ids})
    assert softer.kp_nm_per_rad[knee] == pytest.approx(stiff.kp_nm_per_rad[knee] / 2)
    unknown = servo_stiffness(cfg, {})
    assert not unknown.known.any()
    t, q, roots = _stand(cfg, 1.0)
    assert np.array_equal(compensated_goals(cfg, unknown, t, q, roots), q)  # nothing read: nothing fed forward


def test_standing_the_floor_carries_the_weight_and_the_knees_hold_it(cfg) -> None:  # type: ignore[no-untyped-def]
    t, q, roots = _stand(cfg, 1.0)
    shares = support_shares(cfg.robot, t, q, roots)
    assert np.allclose(shares.sum(axis=1), 1.0) and np.allclose(shares, 0.5, atol=0.05)
    tau = holding_torques(cfg, t, q, roots)
    names = cfg.robot.joint_names
    knees = [names.index("l_knee"), names.index("r_knee")]
    weight_n = cfg.robot.total_mass_kg * 9.81
    # a bent knee holds about half the weight above it at its lever: a torque of the order of a newton-metre
    assert 0.2 < abs(tau[50, knees[0]]) < 0.5 * weight_n * 0.2
    assert tau[50, knees[0]] == pytest.approx(tau[50, knees[1]], rel=0.05)
    stiff = servo_stiffness(cfg, _default_gains(cfg))
    goals = compensated_goals(cfg, stiff, t, q, roots)
    offset = goals - q
    legs = [names.index(j) for j in leg_joints(cfg.robot)]
    others = [j for j in range(len(names)) if j not in legs]
    assert np.abs(offset[:, others]).max() == 0.0  # only the legs are fed forward
    expected = COMPENSATION_SHARE * tau[50, knees[0]] / stiff.kp_nm_per_rad[knees[0]]
    assert offset[50, knees[0]] == pytest.approx(expected, rel=0.05)


def test_in_a_walk_a_sole_takes_the_load_after_it_lands_and_none_in_the_air(cfg) -> None:  # type: ignore[no-untyped-def]
    robot = cfg.robot
    gait = Gait(0.6, 0.1, 0.02, 0.035, 0.3, 0.4)
    n = 60
    s = np.linspace(0.0, 1.0, n)
    path = np.column_stack([s * 5.0, 0.5 * s, np.zeros(n), np.zeros(n)])
    walk = generate_walk(robot, retime_steps(footsteps_along(path, robot.steps), gait), gait=gait)
    shares = support_shares(robot, walk.t_s, walk.q, walk.root_in_world)
    assert np.allclose(shares.sum(axis=1), 1.0)
    up = walk.feet_in_world[:, :, 2] > 1e-6
    assert np.all(shares[up] == 0.0)
    # the walking pattern's own shares (its preview ZMP between the soles): nearly the same (here the ZMP is the
    # multibody centre of mass's, by differences)
    diff = np.abs(shares - load_shares(walk)).max(axis=1)
    assert diff.mean() < 0.03 and np.mean(diff < 0.05) > 0.85


@settings(max_examples=40, deadline=None)
@given(p_gains=st.lists(st.integers(min_value=50, max_value=3000), min_size=1, max_size=1),
       torque_scale=st.floats(min_value=-30.0, max_value=30.0), seed=st.integers(0, 2**16))
def test_fed_forward_goals_stay_within_every_servos_limits(cfg, p_gains: list[int], torque_scale: float,
                                                           seed: int) -> None:  # type: ignore[no-untyped-def]
    """Whatever the torques and gains, the goals keep within the position limits and under the velocity bound."""
    import blendwalk.compliance as compliance

    rng = np.random.default_rng(seed)
    t, q, roots = _stand(cfg, 0.5)
    q = q + 0.05 * np.sin(np.linspace(0, 6, len(t)))[:, None] * rng.standard_normal(q.shape[1])
    stiff = servo_stiffness(cfg, {i: {Item.POSITION_P_GAIN: p_gains[0]} for i in cfg.servo_map.ids})
    fake = torque_scale * rng.standard_normal((len(t), q.shape[1])) * np.sin(np.linspace(0, 40, len(t)))[:, None]
    original = compliance.holding_torques
    compliance.holding_torques = lambda *_: fake  # type: ignore[assignment]
    try:
        goals = compensated_goals(cfg, stiff, t, q, roots)
    finally:
        compliance.holding_torques = original
    specs = [cfg.servo_map.by_joint(n) for n in cfg.robot.joint_names]
    lower = np.array([s.min_position_rad for s in specs])
    upper = np.array([s.max_position_rad for s in specs])
    assert np.all(goals >= lower - 1e-12) and np.all(goals <= upper + 1e-12)
    speed = np.abs(np.diff(goals, axis=0)) / np.diff(t)[:, None]
    limit = np.array([s.max_velocity_rad_s for s in specs])
    planned = (np.abs(np.diff(q, axis=0)) / np.diff(t)[:, None]).max(axis=0)
    assert np.all(speed <= np.maximum(limit, planned) + 1e-9)


def test_fed_forward_a_crouch_sags_less_in_the_twin(cfg, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    motion = hold(cfg.robot, crouch(cfg.robot), 2.0)
    q = motion.q_rad
    knee = cfg.robot.joint_names.index("l_knee")
    sag = {}
    for ff in (False, True):
        result, verdict = dry_run_plan(cfg, motion, np.zeros((0, 5)), tmp_path / f"ff{ff}.mcap", {}, feedforward=ff)
        assert verdict is not None and not verdict.fell
        assert result.scaling.stretch == 1.0
        trace = result.twin.trace.arrays()
        sag[ff] = abs(float(trace["q_rad"][-1, knee] - q[-1, knee]))
    assert sag[False] > 0.015  # the knee sags a degree or more on its own
    assert sag[True] < 0.3 * sag[False]
    # the review says when the goals were fed forward, and how far from the plan
    from blendwalk.review import format_summary, review_log

    fed, plain = review_log(tmp_path / "ffTrue.mcap"), review_log(tmp_path / "ffFalse.mcap")
    assert "rad from the plan" in fed.feedforward and "knee" in fed.feedforward
    assert plain.feedforward == "" and "fed forward" not in format_summary(plain)
