"""The shared supply: a reservoir whose pressure sags when its members' valves draw together."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from pneumarm.actuator import activation
from pneumarm.actuator.bridge import CallbackDispatcher, reservoir_draw, reservoir_rates
from pneumarm.actuator.parameters import Supply
from pneumarm.actuator.supply import regulator_flow
from pneumarm.errors import ParameterError
from pneumarm.model.loader import load_model
from pneumarm.model.preflight import check_timestep, reservoir_rate

ARM = "mm2_arm"


def _on_line(model, set_pressure: float | None = None, **supply_changes):
    """The arm with every joint drawing from its shipped supply "line" (optionally changed)."""
    supply = dataclasses.replace(model.supplies["line"], **supply_changes)
    if set_pressure is not None:
        supply = dataclasses.replace(supply, set_pressure=set_pressure)
    members = {j: dataclasses.replace(p, supply="line") for j, p in model.parameters.items()}
    return model.with_changes(parameters=members, supplies={"line": supply})


def _step_open_loop(pneumatic, duties: dict[str, float], steps: int, native: bool = True,
                    integrator: int = mujoco.mjtIntegrator.mjINT_EULER) -> tuple[mujoco.MjData, list[np.ndarray]]:
    """Step the raw model ``steps`` times at fixed PWM duties from its home keyframe; act after each step."""
    m = pneumatic.model
    m.opt.integrator = integrator
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home"))
    for j, joint in enumerate(pneumatic.joints):
        d.ctrl[pneumatic.actuator_ids[j]] = duties.get(joint, 0.0)
    history = []
    CallbackDispatcher.acquire(native)
    try:
        for _ in range(steps):
            mujoco.mj_step(m, d)
            history.append(d.act.copy())
    finally:
        CallbackDispatcher.release()
    return d, history


@pytest.fixture(scope="module")
def arm():
    return load_model(ARM)


def test_supply_table_without_members_adds_nothing(arm) -> None:
    # The shipped arm declares "line" but no joint joins it: no reservoir, today's model.
    assert "line" in arm.supplies and arm.reservoirs == {}
    assert arm.model.nu == len(arm.joints)
    assert list(arm.supply_addresses) == [-1] * len(arm.joints)


def test_reservoir_is_a_forceless_actuator_after_its_members(arm) -> None:
    shared = _on_line(arm)
    m = shared.model
    rid = shared.reservoir_ids["line"]
    assert rid == m.nu - 1 and m.nu == len(arm.joints) + 1
    assert m.actuator_actnum[rid] == activation.RESERVOIR_SIZE
    assert m.actuator_gear[rid, 0] == 0.0 and m.actuator_gainprm[rid, 0] == 0.0
    home = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home")
    adr = shared.reservoirs["line"]
    assert m.key_act[home, adr + activation.RESERVOIR_PRESSURE] == shared.supplies["line"].set_pressure
    d, _ = _step_open_loop(shared, {j: 1.0 for j in shared.joints}, 5)
    assert d.actuator_force[rid] == 0.0


@pytest.mark.parametrize("native", [True, False])
def test_reservoir_sums_its_members_draw_in_the_same_pass(arm, native: bool) -> None:
    # MuJoCo evaluates act_dyn in actuator order: the reservoir sees its members' act_dot of
    # this pass, so dp_r/dt = R T (q_reg - their draw) / V exactly. Their draw is their air
    # meters' sum plus what the accumulators relieve (chamber 2 compressed: joints extending).
    shared = _on_line(arm, volume=2e-4)
    d, _ = _step_open_loop(shared, {"lift": 1.0, "extend": 1.0, "base_yaw": 0.6}, 400, native=native)
    m = shared.model
    CallbackDispatcher.acquire(native)
    try:
        mujoco.mj_forward(m, d)
    finally:
        CallbackDispatcher.release()
    adr = shared.reservoirs["line"]
    rid = shared.reservoir_ids["line"]
    meters = sum(d.act_dot[a] for a in shared.mass_addresses)
    drawn = reservoir_draw(m, d, rid)
    assert 0.0 < meters < drawn  # the extending joints' accumulators relieve to atmosphere
    assert d.act_dot[adr + activation.RESERVOIR_DRAWN] == pytest.approx(drawn, rel=1e-12)
    expected = reservoir_rates(m.actuator_dynprm[rid], float(d.act[adr + activation.RESERVOIR_PRESSURE]), drawn)
    assert d.act_dot[adr + activation.RESERVOIR_DELIVERED] == expected[0]
    assert d.act_dot[adr + activation.RESERVOIR_PRESSURE] == pytest.approx(expected[1], rel=1e-12)


@pytest.mark.parametrize("integrator", [mujoco.mjtIntegrator.mjINT_EULER, mujoco.mjtIntegrator.mjINT_RK4])
def test_mass_balance_of_the_reservoir(arm, integrator: int) -> None:
    # Isothermal: V/(R T) (p_r - p_set) = m_delivered - m_drawn; with the joints only filling
    # and exhausting (no accumulator relief) m_drawn is the sum of their air meters.
    shared = _on_line(arm, volume=3e-4, flow_limit=1e-3)
    d, history = _step_open_loop(shared, {"lift": 1.0, "extend": 0.7, "gripper": 1.0, "base_yaw": 0.3}, 3000,
                                 integrator=integrator)
    params = shared.parameters["lift"]
    supply = shared.supplies["line"]
    adr = shared.reservoirs["line"]
    stored = supply.volume / (params.gas_constant * params.supply_temperature)
    drawn = float(d.act[adr + activation.RESERVOIR_DRAWN])
    assert drawn >= float(sum(d.act[a] for a in shared.mass_addresses))
    delivered = float(d.act[adr + activation.RESERVOIR_DELIVERED])
    change = stored * (float(d.act[adr + activation.RESERVOIR_PRESSURE]) - supply.set_pressure)
    assert delivered > 0.0 and drawn > delivered  # it sagged and the regulator worked
    assert change == pytest.approx(delivered - drawn, rel=1e-6)
    assert min(a[adr + activation.RESERVOIR_PRESSURE] for a in history) < supply.set_pressure - 0.5 * supply.band


def test_sag_couples_the_joints(arm) -> None:
    # One joint filling alone against all filling together (20 ms, every fill choked): the
    # reservoir falls further and the lone joint's chamber fills more slowly when the others draw too.
    alone = _on_line(arm, volume=2e-4, set_pressure=500e3)
    _, lone = _step_open_loop(alone, {"lift": 1.0}, 200)
    _, crowd = _step_open_loop(alone, {j: 1.0 for j in alone.joints}, 200)
    adr = alone.reservoirs["line"] + activation.RESERVOIR_PRESSURE
    lift = alone.pressure_addresses[alone.joints.index("lift")]
    assert crowd[-1][adr] < lone[-1][adr] < 500e3
    assert crowd[-1][lift] < lone[-1][lift]


def test_huge_reservoir_above_every_set_point_is_bit_identical_to_fixed_supplies(arm) -> None:
    # p_r >= ps1 for every member: the valves see min(ps1, p_r) = ps1, today's supply bit for bit.
    shared = _on_line(arm, volume=1e3)
    duties = {"lift": 1.0, "extend": 0.5, "gripper": 1.0, "base_yaw": 0.7, "wrist_roll": 0.4}
    d_fixed, fixed = _step_open_loop(arm.with_parameters(), duties, 800)
    d_shared, line = _step_open_loop(shared, duties, 800)
    na = arm.model.na
    assert all(np.array_equal(a[:na], b[:na]) for a, b in zip(fixed, line))
    assert np.array_equal(d_fixed.qpos, d_shared.qpos)


def test_very_large_reservoir_at_the_set_point_equals_a_fixed_supply(arm) -> None:
    # Every member at ps1 = p_set: the reservoir sags by at most R T m_drawn / V (V = 1e6 m^3,
    # a few grams drawn: below a millipascal), so the chamber pressures agree to far below a pascal.
    ps = {j: p.supply_pressure for j, p in arm.parameters.items()}
    fixed_model = arm.with_parameters(**{j: dataclasses.replace(p, supply_pressure=500e3)
                                         for j, p in arm.parameters.items()})
    members = {j: dataclasses.replace(p, supply_pressure=500e3, supply="line") for j, p in arm.parameters.items()}
    shared = arm.with_changes(parameters=members, supplies={"line": dataclasses.replace(
        arm.supplies["line"], volume=1e6, set_pressure=500e3)})
    assert min(ps.values()) <= 500e3
    duties = {j: 1.0 for j in arm.joints}
    _, fixed = _step_open_loop(fixed_model, duties, 1500)
    d, line = _step_open_loop(shared, duties, 1500)
    params = arm.parameters["lift"]
    drawn = float(d.act[shared.reservoirs["line"] + activation.RESERVOIR_DRAWN])
    bound = params.gas_constant * params.supply_temperature * drawn / 1e6
    adr = shared.reservoirs["line"] + activation.RESERVOIR_PRESSURE
    # The sag is the bound itself while the regulator's flow stays negligible (q_max sag/band ~ 1e-11
    # kg/s); 1500 Euler updates of 5e5 Pa round off by at most 1500 ulp = 9e-8 Pa.
    assert 0.0 < 500e3 - min(a[adr] for a in line) <= bound + 1e-7
    p1 = shared.pressure_addresses
    worst = max(float(np.max(np.abs(a[p1] - b[p1]))) for a, b in zip(fixed, line))
    assert worst < 1e-3


def test_member_supply_pressure_above_the_set_point_is_refused(arm) -> None:
    lift = dataclasses.replace(arm.parameters["lift"], supply="line", supply_pressure=700e3)
    with pytest.raises(ParameterError, match=r"supply_pressure = 700000 Pa: must be <= set_pressure = 600000"):
        arm.with_parameters(lift=lift)


def test_unknown_supply_name_is_refused(arm) -> None:
    with pytest.raises(ParameterError, match=r"supply = 'mains': must be one of \['line'\]"):
        arm.with_parameters(lift=dataclasses.replace(arm.parameters["lift"], supply="mains"))


def test_supply_fields_are_validated() -> None:
    with pytest.raises(ParameterError, match="volume"):
        Supply(volume=0.0, set_pressure=6e5, flow_limit=1e-3)
    with pytest.raises(ParameterError, match="flow_limit"):
        Supply(volume=1e-3, set_pressure=6e5, flow_limit=-1.0)


def test_regulator_law() -> None:
    assert regulator_flow(6e5, 6e5, 4e-3, 2e4) == 0.0
    assert regulator_flow(5.9e5, 6e5, 4e-3, 2e4) == pytest.approx(2e-3)
    assert regulator_flow(3e5, 6e5, 4e-3, 2e4) == 4e-3
    assert regulator_flow(6.5e5, 6e5, 4e-3, 2e4) == 0.0  # no backflow into the line


def test_preflight_covers_the_reservoir(arm) -> None:
    tiny = _on_line(arm, volume=1e-8)
    rate = reservoir_rate(tiny.supplies["line"], list(tiny.parameters.values()))
    assert rate * 1e-4 > 1.0
    with pytest.raises(ParameterError, match=r"reservoir of supply 'line'.*volume = 1e-08 m\^3"):
        check_timestep(tiny, tiny.model, 1e-4, "euler")
    check_timestep(_on_line(arm), arm.model, 1e-4, "euler")  # the shipped 1 l reservoir is fine


def test_a_diverged_reservoir_is_named_by_the_health_check(arm) -> None:
    from pneumarm.simulation import health

    shared = _on_line(arm)
    limits = health.HealthLimits.of(shared)
    index = shared.reservoirs["line"] + activation.RESERVOIR_PRESSURE
    message = health.failure_message(health.NON_FINITE_ACT, index, float("nan"), 0.1, limits, shared.model, 1e-4, [])
    assert "reservoir 'supply_line'" in message and "larger volume or band" in message
