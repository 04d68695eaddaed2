"""Pre-flight checks of parameter relations, before any step is taken.

Each actuator's parameters are valid on their own (:class:`pneumarm.actuator.parameters.ActuatorParameters`
checks every field); these checks look at how they combine with the model and the integration:

- :func:`check_stroke_volumes`: chamber 1 keeps a positive volume V0 + D1 gear (q - q_ref) over
  the whole joint range, so the gas law stays defined wherever the joint can go.
- :func:`raised_time_constants`: the MuJoCo constraints (stick-slip friction, joint limits,
  contacts, equalities) whose solref time constant is below 2 dt, which MuJoCo silently raises to
  2 dt: a larger step makes them softer than the model states (a note, not a refusal).
- :func:`check_timestep`: the fastest chamber time constant (smallest volume, largest port, plus
  the leaks' decay rate, :func:`leak_rate`, and a closed port's leakage with valve dynamics)
  against the time step and the stability and accuracy limit of the integrator; and the same for
  each shared supply's reservoir (:func:`reservoir_rate`). A valve held part-open is never stiffer
  than fully open (its rate is the ports' blend), so the fully open ports cover valve dynamics.
  A tube's volume is part of the chamber's (``ActuatorParameters.chamber_volume``), and its
  resistance in series only lowers a port's flow and its slope, so the valve's ports alone bound
  the rate of chamber and tube together.

The derivation of the stiffness limit is in docs/physics.md ("Stiffness of the chamber"). In
short, for a chamber of volume V behind a port whose choked mass flow is ``c_port p_up /
sqrt(T_up)``, the pressure rate near a port's pressure behaves like

    dp/dt = -lambda p                      (choked exhaust; lambda = n R sqrt(T) c_port / V)
    dp/dt = lambda k sqrt(p_eq) sqrt(e)    (subsonic, e = p_eq - p -> 0; k from N(r) near r = 1)

The first is a linear decay: explicit Euler keeps p > 0 only for h lambda < 1 (RK4 is stable
for h lambda < 2.785). A choked fill rises at the constant rate lambda p_s: an Euler step from
just below r_c p_s overshoots the supply unless h lambda <= 1 - r_c (+ the tolerance share).
The second has an infinite slope at e = 0: any explicit step ends in a two-step chatter of
amplitude e* = kappa k^2 (h lambda)^2 p_eq around the port pressure (kappa = 1/4 for Euler,
0.0607 for RK4, found by iterating the scalar map). The check asks for e* to stay below half the
health monitor's pressure tolerance.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Protocol

import mujoco
import numpy as np

from pneumarm.actuator.parameters import PRESSURE_TOLERANCE, ActuatorParameters
from pneumarm.actuator.supply import Supply
from pneumarm.errors import ParameterError
from pneumarm.model.joint_kind import JointKind
from pneumarm.physics import pneumatics as phys

__all__ = ["CHATTER_FACTOR", "LINEAR_LIMIT", "PneumaticJoints", "StiffnessLimit", "check_stroke_volumes",
           "check_timestep", "leak_rate", "raised_time_constants", "reservoir_rate", "stiffness_limit",
           "stroke_volume_range"]

LINEAR_LIMIT = {"euler": 1.0, "implicit": 1.0, "implicitfast": 1.0, "rk4": 2.785}
"""Largest h*lambda on dp/dt = -lambda p: positivity of explicit Euler (MuJoCo's euler, implicit
and implicitfast all integrate the activation by explicit Euler), the real-axis stability limit
of classical RK4."""
CHATTER_FACTOR = {"euler": 0.25, "implicit": 0.25, "implicitfast": 0.25, "rk4": 0.0607}
"""kappa of the limit-cycle amplitude e* = kappa (h c)^2 of de/dt = -c sign(e) sqrt(|e|)."""
CHATTER_SHARE = 0.5
"""Share of the health monitor's pressure tolerance that the numerical chatter may use [-]."""


def stroke_volume_range(model: mujoco.MjModel, joint_id: int, params: ActuatorParameters,
                        gear: float) -> tuple[float, float]:
    """Smallest and largest chamber-1 volume over the joint's range in [m^3].

    Raises:
        ParameterError: if the joint is not limited (its volume would be unbounded).
    """
    owner = f"ActuatorParameters[{params.joint}]"
    if not model.jnt_limited[joint_id]:
        raise ParameterError(f"{owner}: joint {params.joint!r} must be limited (range in the MJCF): chamber 1 "
                             "holds V0 + D1 (q - reference_position), which must stay positive over the stroke")
    low, high = float(model.jnt_range[joint_id, 0]), float(model.jnt_range[joint_id, 1])
    ends = [float(params.chamber_volume(q, gear)) for q in (low, high)]
    return min(ends), max(ends)


def check_stroke_volumes(model: mujoco.MjModel, joint_id: int, params: ActuatorParameters, gear: float) -> None:
    """Refuse a chamber whose volume is not positive somewhere on the stroke.

    Raises:
        ParameterError: naming reference_position and dead_volume, the volume reached and the
            range of reference_position (or the dead volume) that would work.
    """
    v_min, _ = stroke_volume_range(model, joint_id, params, gear)
    if v_min > 0.0:
        return
    unit = JointKind.of_mujoco(int(model.jnt_type[joint_id]), f"joint {params.joint!r}").si_unit
    low, high = model.jnt_range[joint_id]
    d1, v0 = params.controlled_displacement, params.dead_volume
    # V0 + D1 gear (q - q_ref) > 0 at the end chamber 1 is smallest.
    if gear > 0:
        allowed = f"reference_position < {low + v0 / d1:g}"
    else:
        allowed = f"reference_position > {high - v0 / d1:g}"
    raise ParameterError(
        f"ActuatorParameters[{params.joint}].reference_position = {params.reference_position!r} {unit}: chamber 1 "
        f"volume V0 + D1 (q - reference_position) reaches {v_min:.3g} m^3 on the joint range [{low:g}, {high:g}] "
        f"{unit} (dead_volume = {v0:g} m^3): must stay > 0; allowed with this dead_volume: {allowed}, or a "
        f"dead_volume > {v0 - v_min:.3g} m^3")


@dataclass(frozen=True)
class StiffnessLimit:
    """The fastest chamber dynamics of one actuator and the largest time step it allows.

    Attributes:
        joint: Joint name.
        port: "fill" or "exhaust": the port that sets the limit.
        rate: lambda of that port at the smallest chamber volume in [1/s].
        volume: The smallest chamber volume in [m^3].
        max_timestep: Largest time step the integrator handles in [s].
    """

    joint: str
    port: str
    rate: float
    volume: float
    max_timestep: float


def leak_rate(params: ActuatorParameters, volume: float, temperature: float, exponent: float) -> float:
    """Largest decay rate lambda [1/s] the leaks give chamber 1 at volume ``volume`` [m^3] (0: no leak).

    Laminar: dp/dt = -n C (p^2 - p_d^2)/V, whose slope 2 n C p / V is largest at the supply
    pressure; orifice: a choked port of area Cd*A, n R sqrt(T) A K / V like the valve's exhaust
    (``temperature``: the hottest chamber gas in [K]).
    """
    leakage = params.leakage
    size = leakage.seal + leakage.atmosphere
    if size <= 0.0:
        return 0.0
    if leakage.law == "laminar":
        return 2.0 * exponent * size * params.supply_pressure / volume
    constant = float(phys.flow_constant(params.heat_capacity_ratio, params.gas_constant))
    return exponent * params.gas_constant * math.sqrt(temperature) * size * constant / volume


def stiffness_limit(params: ActuatorParameters, volume: float, integrator: str,
                    pressure_tolerance: float = PRESSURE_TOLERANCE) -> StiffnessLimit:
    """Largest time step for one chamber of smallest volume ``volume`` [m^3] (docs/physics.md).

    Args:
        params: The actuator's parameters.
        volume: Smallest chamber-1 volume over the stroke in [m^3].
        integrator: MuJoCo integrator name ("euler", "implicit", "implicitfast", "rk4").
        pressure_tolerance: The health monitor's allowed pressure excursion as a fraction of
            p_supply - p_atm [-].
    """
    energy = params.thermal_model == "energy"
    exponent = params.heat_capacity_ratio if energy else params.polytropic_exponent
    p4, ps = params.atmospheric_pressure, params.supply_pressure
    # Hottest chamber gas on the polytrope from p4 to ps (a compression from the exhaust state).
    t_max = params.supply_temperature * (ps / p4) ** ((exponent - 1.0) / exponent)
    tolerance = pressure_tolerance * (ps - p4) * CHATTER_SHARE
    best: StiffnessLimit | None = None
    valve = params.valve
    # The leaks act together with either valve port: their decay rate adds to the port's.
    leak = leak_rate(params, volume, t_max, exponent)
    if leak > 0.0:
        limit = LINEAR_LIMIT[integrator] / leak
        best = StiffnessLimit(joint=params.joint, port="leakage", rate=leak, volume=volume, max_timestep=limit)
    ports = {}
    for port in ("fill", "exhaust"):
        constant = valve.choked_flow_constant(port, params.heat_capacity_ratio, params.gas_constant)
        # Fill: dp/dt = n R T1 c p_s / (sqrt(Ts) V); exhaust: n R sqrt(T1) c p / V. Bound both by T_max.
        temperature_factor = t_max / math.sqrt(params.supply_temperature) if port == "fill" else math.sqrt(t_max)
        ports[port] = (constant, exponent * params.gas_constant * temperature_factor * constant / volume)
    # A moving spool (valve dynamics) opens the ports by x and 1 - x, so its rate x lambda_fill +
    # (1 - x) lambda_exhaust never exceeds a fully open port's; a closed port that leaks adds its
    # share eps of its own rate to the open one's (the rate is linear in x: the ends are the worst).
    closed_leakage = params.valve_dynamics.closed_leakage
    for port, p_eq in (("fill", ps), ("exhaust", p4)):
        constant, port_rate = ports[port]
        if constant <= 0.0:  # a plugged port never flows
            continue
        shut_rate = ports["exhaust" if port == "fill" else "fill"][1]
        rate = port_rate + closed_leakage * shut_rate + leak
        k = valve.root_slope(port, params.heat_capacity_ratio)
        # Cd = Ca - Cb r can vanish at r = 1 (Ca = Cb): then the flow has no singular slope.
        chatter = math.sqrt(tolerance / (CHATTER_FACTOR[integrator] * k * k * p_eq)) if k > 0.0 else math.inf
        limit = min(LINEAR_LIMIT[integrator], chatter)
        if port == "fill" and integrator != "rk4":
            # A choked fill rises at the constant rate lambda p_s: an Euler step from just below
            # r_c p_s must not land beyond the supply by more than the tolerance share.
            limit = min(limit, 1.0 - valve.critical_ratio("fill", params.heat_capacity_ratio) + tolerance / ps)
        limit /= rate
        if best is None or limit < best.max_timestep:
            best = StiffnessLimit(joint=params.joint, port=port, rate=rate, volume=volume, max_timestep=limit)
    if best is None:
        return StiffnessLimit(joint=params.joint, port="none", rate=0.0, volume=volume, max_timestep=math.inf)
    return best


def reservoir_rate(supply: Supply, members: list[ActuatorParameters]) -> float:
    """Largest decay rate lambda [1/s] of a shared supply's reservoir pressure (docs/physics.md, "A shared supply").

    Linearised about a pressure p_r, dp_r/dt = R T/V (q_reg(p_r) - sum of the members' fills): the
    regulator's slope is q_max / band inside its band, and a member's choked fill c p_r / sqrt(T)
    falls with p_r at c / sqrt(T) (its largest slope; a subsonic fill's falls as the chamber
    pressure approaches, the slope then is the chamber's, bounded by the chamber check). So
    lambda = R T / V (q_max / band + sum c / sqrt(T)), bounded by LINEAR_LIMIT like a chamber.
    A member whose circuit gives chamber 2 a pressure of its own fills both chambers from the
    reservoir: its chamber-2 valve's fill port (``chamber2_valve``: the circuit's, else chamber 1's
    model; ``four_22``'s fill 2/2 valve of chamber 2) counts too.
    """
    if not members:
        return 0.0
    first = members[0]
    gas_constant, temperature = first.gas_constant, first.supply_temperature
    ports = [(valve, p) for p in members for valve in ((p.valve, p.chamber2_valve) if p.circuit.two_pressures
                                                        else (p.valve,))]
    fills = sum(valve.choked_flow_constant("fill", p.heat_capacity_ratio, p.gas_constant) for valve, p in ports)
    return (gas_constant * temperature / supply.volume
            * (supply.flow_limit / supply.band + fills / math.sqrt(temperature)))


class PneumaticJoints(Protocol):
    """What :func:`check_timestep` reads of a :class:`pneumarm.model.loader.PneumaticModel`.

    The loader imports this module, so this module names the model by its shape instead of
    importing it.
    """

    @property
    def joints(self) -> tuple[str, ...]: ...
    @property
    def parameters(self) -> Mapping[str, ActuatorParameters]: ...
    @property
    def joint_ids(self) -> np.ndarray: ...
    @property
    def gears(self) -> np.ndarray: ...
    @property
    def supplies(self) -> Mapping[str, Supply]: ...
    @property
    def reservoirs(self) -> Mapping[str, int]: ...


def check_timestep(pneumatic: PneumaticJoints, model: mujoco.MjModel, timestep: float, integrator: str,
                   pressure_tolerance: float = PRESSURE_TOLERANCE) -> None:
    """Refuse a time step too large for the stiffest chamber of the model.

    Args:
        pneumatic: The :class:`pneumarm.model.loader.PneumaticModel`.
        model: The compiled model the simulator steps (its joint ranges).
        timestep: Physics step in [s].
        integrator: MuJoCo integrator name.
        pressure_tolerance: The health monitor's allowed pressure excursion [-].

    Raises:
        ParameterError: naming the time step, the joint and the parameters that make it stiff,
            and the largest stable time step (and that of RK4 when it would allow more).
    """
    p = pneumatic
    chambers = [(joint, p.parameters[joint], int(p.joint_ids[j]), float(p.gears[j]))
                for j, joint in enumerate(p.joints)]
    # A circuit's chamber 2 with its own pressure: the same check on the opposite gear.
    second = getattr(p, "chamber2_parameters", {})
    chambers += [(params.joint, params, int(p.joint_ids[j]), -float(p.gears[j]))
                 for j, joint in enumerate(p.joints) if joint in second for params in [second[joint]]]
    for joint, params, jid, gear in chambers:
        v_min, _ = stroke_volume_range(model, jid, params, gear)
        limit = stiffness_limit(params, v_min, integrator, pressure_tolerance)
        if timestep <= limit.max_timestep:
            continue
        other = ""
        if integrator != "rk4":
            rk4 = stiffness_limit(params, v_min, "rk4", pressure_tolerance).max_timestep
            if rk4 >= timestep:
                other = f", or integrator = 'rk4' (stable up to {rk4:.3g} s)"
            else:
                other = f" (rk4: {rk4:.3g} s)"
        leakage = params.leakage
        leaks = f"leakage seal = {leakage.seal:g}, atmosphere = {leakage.atmosphere:g} ({leakage.law})"
        if limit.port == "leakage":
            area = leaks
        else:
            area = params.valve.describe_port(limit.port) + (f" with {leaks}" if leakage.active else "")
            if params.valve_dynamics.closed_leakage > 0.0:
                area += f" and valve_dynamics.closed_leakage = {params.valve_dynamics.closed_leakage:g}"
        volume = f"dead_volume = {params.dead_volume:g} m^3"
        if params.tube.active:
            volume += f" and tube volume {params.tube.volume:.3g} m^3"
        raise ParameterError(
            f"timestep = {timestep:g} s: too large for the chamber of joint {joint!r} with integrator "
            f"{integrator!r}: {volume} (smallest volume on the stroke "
            f"{v_min:.3g} m^3) and valve {area} give a {limit.port} time constant of {1.0 / limit.rate:.3g} s; "
            f"the largest stable timestep is {limit.max_timestep:.3g} s{other}; or raise dead_volume "
            f"(docs/physics.md, 'Stiffness of the chamber')")
    for name in p.reservoirs:
        supply = p.supplies[name]
        members = [p.parameters[j] for j in p.joints if p.parameters[j].supply == name]
        rate = reservoir_rate(supply, members)
        largest = LINEAR_LIMIT[integrator] / rate
        if timestep > largest:
            raise ParameterError(
                f"timestep = {timestep:g} s: too large for the reservoir of supply {name!r} with integrator "
                f"{integrator!r}: volume = {supply.volume:g} m^3, flow_limit = {supply.flow_limit:g} kg/s, band = "
                f"{supply.band:g} Pa and the fill ports of its {len(members)} members (both chambers' valves of a "
                f"two-pressure circuit) give a time constant of "
                f"{1.0 / rate:.3g} s; the largest stable timestep is {largest:.3g} s; or raise volume or band "
                f"(docs/physics.md, 'A shared supply')")


def raised_time_constants(model: mujoco.MjModel) -> list[str]:
    """One message per kind of constraint whose solref time constant MuJoCo raises at this step.

    MuJoCo keeps a positive solref time constant no smaller than 2 ``opt.timestep`` (unless the
    refsafe flag is disabled) and says nothing, so at a larger step the stick-slip, the limits, the
    contacts or an equality are softer than the model states. Checked: the friction loss of every
    dof that has one, every limited joint, every colliding geom and every equality. Empty when
    nothing is raised.
    """
    if model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_REFSAFE:
        return []
    floor = 2.0 * float(model.opt.timestep)
    obj = mujoco.mjtObj
    kinds = (  # (kind, solref rows, which rows are in use, the named object of each row, its type)
        ("friction loss", model.dof_solref, model.dof_frictionloss > 0.0, model.dof_jntid, obj.mjOBJ_JOINT),
        ("joint limit", model.jnt_solref, model.jnt_limited.astype(bool), np.arange(model.njnt), obj.mjOBJ_JOINT),
        ("contact", model.geom_solref, (model.geom_contype | model.geom_conaffinity) != 0, np.arange(model.ngeom),
         obj.mjOBJ_GEOM),
        ("equality", model.eq_solref, np.ones(model.neq, dtype=bool), np.arange(model.neq), obj.mjOBJ_EQUALITY),
    )
    messages = []
    for kind, solref, used, owners, objtype in kinds:
        raised = [i for i in range(len(solref)) if used[i] and 0.0 < solref[i, 0] < floor * (1.0 - 1e-12)]
        if raised:
            names = ", ".join(sorted({mujoco.mj_id2name(model, objtype, int(owners[i])) or f"#{int(owners[i])}"
                                      for i in raised}))
            smallest = min(float(solref[i, 0]) for i in raised)
            messages.append(f"timestep {model.opt.timestep:g} s: MuJoCo raises the solref time constant of the "
                            f"{kind} constraints of {names} (from {smallest * 1e3:g} ms) to 2 dt = {floor * 1e3:g} ms, "
                            f"so they are softer than the model states (a smaller step keeps them)")
    return messages
