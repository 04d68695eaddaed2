"""A shared supply feeding both chambers' valves of a two-pressure circuit (docs/physics.md, "A shared supply")."""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from pneumarm.actuator import activation
from pneumarm.actuator.bridge import CallbackDispatcher, member_draw, reservoir_draw
from pneumarm.actuator.parameters import Circuit
from pneumarm.actuator.supply import Supply
from pneumarm.errors import ParameterError
from pneumarm.model.loader import PneumaticModel
from pneumarm.model.preflight import LINEAR_LIMIT, check_timestep, reservoir_rate

# Above the single axis's ps1 (372 kPa), so a reservoir that never sags below it feeds ps1.
LINE = Supply(volume=1e-4, set_pressure=400e3, flow_limit=1e-3)
SMALL = Supply(volume=3e-5, set_pressure=400e3, flow_limit=3e-4)
"""A reservoir the two chambers drain below ps1 (the regulator's 0.3 g/s is less than a fill's flow)."""


def on_line(model: PneumaticModel, kind: str, supply: Supply | None = LINE, **changes: object) -> PneumaticModel:
    """The single axis with circuit ``kind``, on the shared supply ``supply`` (None: its fixed supply)."""
    params = dataclasses.replace(model.parameters["extend"], circuit=Circuit(kind=kind),
                                 supply="" if supply is None else "line", **changes)
    return model.with_changes(parameters={"extend": params}, supplies={} if supply is None else {"line": supply})


def step_open_loop(model: PneumaticModel, commands: list[tuple[int, float, float]], native: bool = True,
                   ) -> tuple[mujoco.MjData, list[np.ndarray]]:
    """Step the raw model from its first keyframe; ``commands``: (steps, u1, u2) phases. act after each step."""
    m = model.model
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    chamber1, chamber2 = int(model.actuator_ids[0]), int(model.chamber2_actuator_ids[0])
    history = []
    CallbackDispatcher.acquire(native)
    try:
        for steps, u1, u2 in commands:
            d.ctrl[chamber1], d.ctrl[chamber2] = u1, u2
            for _ in range(steps):
                mujoco.mj_step(m, d)
                history.append(d.act.copy())
        mujoco.mj_forward(m, d)  # act_dot of the final state
    finally:
        CallbackDispatcher.release()
    return d, history


# closed_center_53: one spool, chamber 2's command -u1 (chamber 1 fills, then chamber 2 fills);
# two_3way: both chambers' 3-way valves fill at once.
PHASES = {"closed_center_53": [(1500, 1.0, -1.0), (1500, -1.0, 1.0)],
          "two_3way": [(1500, 1.0, 0.6), (1500, 0.3, 1.0)]}


@pytest.mark.parametrize("kind", sorted(PHASES))
def test_both_chambers_valves_are_members_of_the_reservoir(single_axis: PneumaticModel, kind: str) -> None:
    model = on_line(single_axis, kind)
    m, user = model.model, model.model.actuator_user
    rid = model.reservoir_ids["line"]
    address = model.reservoirs["line"] + activation.RESERVOIR_PRESSURE
    for aid in (int(model.actuator_ids[0]), int(model.chamber2_actuator_ids[0])):
        assert aid < rid  # evaluated before the reservoir in each pass
        assert user[aid, activation.USER_SUPPLY] == activation.SUPPLY_MEMBER
        assert user[aid, activation.USER_SUPPLY_ACT] == address
        assert user[aid, activation.USER_SUPPLY_ACTUATOR] == rid
    assert m.nu == 3 and list(model.supply_addresses) == [address]


@pytest.mark.parametrize("kind", sorted(PHASES))
def test_mass_balance_of_a_reservoir_feeding_both_chambers(single_axis: PneumaticModel, kind: str) -> None:
    """V/(R T) (p_r - p_set) = m_delivered - m_drawn, and the draw is both chambers' air meters."""
    model = on_line(single_axis, kind, SMALL)
    d, history = step_open_loop(model, PHASES[kind])
    params, supply = model.parameters["extend"], model.supplies["line"]
    adr = model.reservoirs["line"]
    meter1, meter2 = int(model.mass_addresses[0]), int(model.chamber2_mass_addresses[0])
    # Each chamber filled in one phase: both valves drew real air from the reservoir.
    assert d.act[meter1] > 1e-5 and d.act[meter2] > 1e-5
    # A two-pressure member has no accumulator: each chamber's draw is its air meter, its valve's fill.
    m = model.model
    for aid, meter in ((int(model.actuator_ids[0]), meter1), (int(model.chamber2_actuator_ids[0]), meter2)):
        start, count = m.actuator_actadr[aid], m.actuator_actnum[aid]
        draw = member_draw(m.actuator_dynprm[aid], m.actuator_gainprm[aid], m.actuator_biasprm[aid],
                           m.actuator_user[aid], float(d.actuator_velocity[aid]), d.act_dot[start:start + count])
        assert draw == d.act_dot[meter]
    rid = model.reservoir_ids["line"]
    assert d.act_dot[adr + activation.RESERVOIR_DRAWN] == d.act_dot[meter1] + d.act_dot[meter2]
    assert reservoir_draw(m, d, rid) == d.act_dot[meter1] + d.act_dot[meter2]
    drawn = float(d.act[adr + activation.RESERVOIR_DRAWN])
    assert drawn == pytest.approx(float(d.act[meter1] + d.act[meter2]), rel=1e-9)
    delivered = float(d.act[adr + activation.RESERVOIR_DELIVERED])
    stored = supply.volume / (params.gas_constant * params.supply_temperature)
    change = stored * (float(d.act[adr + activation.RESERVOIR_PRESSURE]) - supply.set_pressure)
    assert delivered > 0.0 and drawn > delivered  # it sagged and the regulator worked
    assert change == pytest.approx(delivered - drawn, rel=1e-6)
    # The sag reached below the valves' ps1: the members were fed the reservoir's pressure.
    assert min(a[adr + activation.RESERVOIR_PRESSURE] for a in history) < params.supply_pressure


@pytest.mark.parametrize("kind", sorted(PHASES))
def test_a_reservoir_that_never_sags_below_ps1_is_a_fixed_supply_bit_for_bit(single_axis: PneumaticModel,
                                                                             kind: str) -> None:
    huge = on_line(single_axis, kind, dataclasses.replace(LINE, volume=1e3))
    fixed = on_line(single_axis, kind, None)
    d_fixed, states = step_open_loop(fixed, PHASES[kind])
    d_line, line = step_open_loop(huge, PHASES[kind])
    na = fixed.model.na
    assert all(np.array_equal(a, b[:na]) for a, b in zip(states, line, strict=True))
    assert np.array_equal(d_fixed.qpos, d_line.qpos)
    assert min(a[huge.reservoirs["line"] + activation.RESERVOIR_PRESSURE] for a in line) > 372e3


@pytest.mark.parametrize("native", [True, False])
def test_python_callbacks_feed_both_chambers_as_the_native_ones(single_axis: PneumaticModel, native: bool) -> None:
    model = on_line(single_axis, "two_3way")
    reference, _ = step_open_loop(model, [(300, 1.0, 0.6)], native=True)
    d, _ = step_open_loop(model, [(300, 1.0, 0.6)], native=native)
    assert np.array_equal(d.act, reference.act)


def test_the_preflight_counts_chamber_2s_valve(single_axis: PneumaticModel) -> None:
    """A reservoir too small for both chambers' fill ports is refused, though chamber 1's alone would pass."""
    two = on_line(single_axis, "closed_center_53")
    params = two.parameters["extend"]
    one_port = reservoir_rate(LINE, [dataclasses.replace(params, circuit=Circuit())])
    both = reservoir_rate(LINE, [params])
    r, t = params.gas_constant, params.supply_temperature
    c = params.valve.choked_flow_constant("fill", params.heat_capacity_ratio, r)
    c2 = params.chamber2_valve.choked_flow_constant("fill", params.heat_capacity_ratio, r)
    assert one_port == pytest.approx(r * t / LINE.volume * (LINE.flow_limit / LINE.band + c / math.sqrt(t)),
                                     rel=1e-12)
    assert both == pytest.approx(r * t / LINE.volume * (LINE.flow_limit / LINE.band + (c + c2) / math.sqrt(t)),
                                 rel=1e-12)
    # A volume whose largest stable Euler step lies between the two: 1e-4 s passes one port, not both.
    volume = LINE.volume * 1e-4 * math.sqrt(both * one_port) / LINEAR_LIMIT["euler"]
    small = on_line(single_axis, "closed_center_53", dataclasses.replace(LINE, volume=volume))
    with pytest.raises(ParameterError, match=r"reservoir of supply 'line'.*both chambers' valves"):
        check_timestep(small, small.model, 1e-4, "euler")
    paper = small.with_parameters(extend=dataclasses.replace(small.parameters["extend"], circuit=Circuit()))
    check_timestep(paper, paper.model, 1e-4, "euler")
