"""The actuator layer's contracts: the layout of a pneumatic actuator's activation and parameter slots.

A pneumatic actuator keeps its chamber state in its ``data.act`` slice (``actdim`` elements)::

    polytropic (eq 3):    [m_net (kg), m_supply (kg), p1 (Pa)]                 actdim 3
    energy balance:       [m_net (kg), m_supply (kg), T1 (K), p1 (Pa)]         actdim 4
    + leakage:            [m_net, m_supply, (T1,) m_seal (kg), m_vent (kg), p1]   actdim + 2
    + valve dynamics:     [..., (leakage,) x (-), command (-), pending (s), p1]    actdim + 3
      (or a tube: its transport delay is the spool's dead time)
    + proportional spool: [..., x (-), p1]                                  actdim + 1

m_net is the net mass into chamber 1, m_supply the mass drawn from the supplies (air use),
T1 the chamber temperature and p1 the chamber pressure, always last: MuJoCo's actuator force is
gain * (the actuator's last activation) + bias. A feature that needs states of its own inserts
a block between the base slots and p1 (so the base slots keep their places and a model without
the feature keeps its actdim): leakage inserts the mass passed across the piston seal into
chamber 2 (m_seal) and the mass vented from chamber 1 to atmosphere (m_vent); valve dynamics
inserts, after it, the spool state (:mod:`pneumarm.physics.spool`): the opening x (1 fill, 0
exhaust position), the command the spool follows and how long the valve's command has differed
from it. Each block's first
slot is packed into the actuator's user row (``USER_LEAK_ACT``, ``USER_VALVE_DYN_ACT``), so the
kernel needs no layout arithmetic and later blocks (a tube's line state, chamber 2's pressure)
can follow in any combination.
The kernel (:mod:`pneumarm.actuator.bridge`), the model loader (:mod:`pneumarm.model.loader`), the simulator's reset and
:attr:`pneumarm.actuator.parameters.ActuatorParameters.activation_size` all read these constants.

Its parameters live in MuJoCo's per-actuator rows (10 slots each), written once at load time by
:func:`pneumarm.actuator.bridge.pack_parameters` and read by the kernel::

    dynprm:  chamber 1 and gas         DYN_*
    gainprm: valve, supply, PWM        GAIN_*  (GAIN_VALVE_FIRST.. : the valve model's own slots)
    biasprm: chamber 2, heat, friction, flow constants   BIAS_*
    user:    the extensions (leakage, varying friction, ...)   USER_*

The user row is MuJoCo's ``actuator_user`` (``nuser_actuator`` = :data:`USER_SIZE` slots, set by
the loader when it compiles the MJCF through ``mujoco.MjSpec``, so no MJCF declares it). Its
first slot holds :data:`USER_LAYOUT`; a row without it (a model compiled elsewhere, fewer user
slots) means every extension is off. Each feature owns a block with its law code first (0: off),
so the kernel tests one slot per feature and a feature at its neutral setting runs today's code::

    0       USER_TAG            USER_LAYOUT: the row is pneumarm's
    1-4     leakage             law (0 off, 1 laminar, 2 orifice), seal and vent sizes, act slot
    5-13    friction            law (0 off, 1 varying), break-away, sliding, excess, v_s, delta,
                                viscous b, pressure coefficients of chambers 1 and 2
    14-20   valve dynamics      law (0 off, 1 linear, 2 lag), opening and closing dead times,
                                opening and closing travel times, closed-port leakage, act slot
    21      reserved            (valve dynamics)
    22-25   shared supply       membership (0 own fixed supply, 1 member of a reservoir), act address
                                of the reservoir's pressure p_r, actuator index of the reservoir, spare
    26-31   circuit             the chamber's valve circuit (0: the paper's), its valve's rest
                                position, the proportional spool's bandwidth, overlap, leakage and
                                act slot
    32-35   tube                law (0 off, 1 on), laminar and turbulent coefficients of the line's
                                resistance, its crossover p_in^2 - p_out^2 (the tube's volume is
                                lumped into the dead volume, its delay into the valve-dynamics block)
    36-37   seal coupling       where the seal leak goes (0 chamber 2's accumulator at ps2, Ts; 1 this
                                chamber 1's seal leaks into its peer's state; 2 this chamber 2
                                receives its peer's seal leak), the peer chamber's actuator index

A seal leak of a joint whose chamber 2 has its own pressure couples the two chamber actuators:
each reads the other's state (p, and T: the energy model's slot, or the polytropic law from the
peer's own dynprm row) through the peer's actuator index (``USER_SEAL_PEER``), and both evaluate
the one seal flow from (p1, T1) to (p2, T2) with the same arguments, chamber 2 negated, so the
mass chamber 1 loses is exactly the mass chamber 2 gains. Chamber 2's actuator then has a leakage
block too: its m_seal is the mass passed from it into chamber 1 (the negative of chamber 1's).

A joint whose circuit gives chamber 2 its own pressure (every circuit but the paper's) gets a
second pneumatic actuator on the same joint with the opposite gear, ``<joint>.chamber2``
(:data:`CHAMBER2_SUFFIX`), with the same activation layout: its p is p2. Each chamber
actuator's ``ctrl`` is then a signed valve command u in [-1, 1]: the PWM keeps the valve in its
commanded position for |u| of the carrier period (u > 0: chamber to supply, u < 0: chamber to
exhaust) and at its rest position for the remainder (``USER_CIRCUIT_REST``: exhaust, as the
paper's 3-way valve, or closed, as a closed-centre 5/3 or a 2/2 pair). A proportional spool
(``USER_CIRCUIT_BANDWIDTH`` > 0) has a spool-position state x in [-1, 1] (one slot before p1)
that follows u with a first-order lag.

A shared supply (:mod:`pneumarm.actuator.supply`) is an actuator of its own, appended by the loader
after every pneumatic actuator, with no force (fixed gain 0, no bias, gear 0) and the state::

    reservoir:            [m_delivered (kg), m_drawn (kg), p_r (Pa)]                actdim 3

m_delivered is the mass the regulator (compressor or supply line) has delivered into the
reservoir, m_drawn the mass its members took from it, p_r its pressure. Its parameters sit in its
dynprm row (SUPPLY_*).
"""

from __future__ import annotations

__all__ = ["BIAS_D2", "BIAS_HA", "BIAS_K", "BIAS_KN", "BIAS_P4", "BIAS_PS2", "BIAS_PWM_EDGES", "BIAS_RC",
           "BIAS_STICTION_EXCESS", "BIAS_STICTION_VELOCITY", "CHAMBER2_SUFFIX", "CIRCUIT_CODES", "CIRCUIT_PAPER",
           "DYN_D1", "DYN_GAMMA", "DYN_LREF", "DYN_N", "DYN_P_REF", "DYN_R", "DYN_TAG", "DYN_THERMAL", "DYN_T_REF",
           "DYN_V0", "EDGES_EXACT", "EDGES_STEP", "FRICTION_OFF", "FRICTION_VARYING", "GAIN_PERIOD", "GAIN_PS1",
           "GAIN_TS", "GAIN_VALVE", "GAIN_VALVE_FIRST", "LEAKAGE_LAMINAR", "LEAKAGE_OFF", "LEAKAGE_ORIFICE",
           "LEAKAGE_SLOTS", "NET_MASS", "PNEUMATIC_TAG", "RESERVOIR_DELIVERED", "RESERVOIR_DRAWN", "RESERVOIR_PRESSURE",
           "RESERVOIR_SIZE", "REST_CLOSED", "REST_EXHAUST", "SEAL_ACCUMULATOR", "SEAL_FROM_PEER", "SEAL_MASS",
           "SEAL_TO_PEER", "SPOOL_COMMAND", "SPOOL_OPENING", "SPOOL_PENDING", "SPOOL_SLOTS", "SUPPLY_BAND",
           "SUPPLY_FLOW_LIMIT", "SUPPLY_GAS_CONSTANT", "SUPPLY_MASS", "SUPPLY_MEMBER", "SUPPLY_OWN",
           "SUPPLY_SET_PRESSURE", "SUPPLY_TAG", "SUPPLY_TEMPERATURE", "SUPPLY_VOLUME", "TEMPERATURE", "THERMAL_ENERGY",
           "THERMAL_POLYTROPIC", "TUBE_OFF", "TUBE_ON", "USER_CIRCUIT", "USER_CIRCUIT_ACT", "USER_CIRCUIT_BANDWIDTH",
           "USER_CIRCUIT_LEAKAGE", "USER_CIRCUIT_OVERLAP", "USER_CIRCUIT_REST", "USER_FRICTION",
           "USER_FRICTION_BREAKAWAY", "USER_FRICTION_DELTA", "USER_FRICTION_EXCESS", "USER_FRICTION_P1",
           "USER_FRICTION_P2", "USER_FRICTION_SLIDING", "USER_FRICTION_VELOCITY", "USER_FRICTION_VISCOUS",
           "USER_LAYOUT", "USER_LEAK", "USER_LEAK_ACT", "USER_LEAK_SEAL", "USER_LEAK_VENT", "USER_SEAL",
           "USER_SEAL_PEER", "USER_SIZE", "USER_SUPPLY", "USER_SUPPLY_ACT", "USER_SUPPLY_ACTUATOR", "USER_TAG",
           "USER_TUBE", "USER_TUBE_CROSSOVER", "USER_TUBE_LAMINAR", "USER_TUBE_TURBULENT", "USER_VALVE_DYN",
           "USER_VALVE_DYN_ACT", "USER_VALVE_DYN_CLOSE_DEAD", "USER_VALVE_DYN_CLOSE_TRAVEL", "USER_VALVE_DYN_LEAK",
           "USER_VALVE_DYN_OPEN_DEAD", "USER_VALVE_DYN_OPEN_TRAVEL", "VALVE_DYNAMICS_LAG", "VALVE_DYNAMICS_LINEAR",
           "VALVE_DYNAMICS_OFF", "VALVE_DYNAMICS_SLOTS", "VALVE_SLOTS", "VENT_MASS", "activation_size", "leakage_slot",
           "pressure_slot", "spool_slot", "valve_dynamics_slot"]

NET_MASS = 0
"""Slot of the net mass into chamber 1 [kg]."""
SUPPLY_MASS = 1
"""Slot of the mass drawn from the supplies since reset [kg]."""
TEMPERATURE = 2
"""Slot of the chamber-1 temperature T1 [K] (energy-balance thermal model only)."""

_SIZES = {"polytropic": 3, "energy": 4}


LEAKAGE_SLOTS = 2
"""Size of the leakage block inserted before p1 when leakage is on."""
SEAL_MASS = 0
"""Offset in the leakage block of the mass passed from chamber 1 across the seal into chamber 2 [kg]."""
VENT_MASS = 1
"""Offset in the leakage block of the mass vented from chamber 1 to atmosphere [kg]."""


VALVE_DYNAMICS_SLOTS = 3
"""Size of the valve-dynamics block inserted before p1 (after the leakage block) when it is on."""
SPOOL_OPENING = 0
"""Offset in the valve-dynamics block of the spool opening x in [0, 1] (1: fill position, 0: exhaust)."""
SPOOL_COMMAND = 1
"""Offset of the command the spool moves towards (1 fill, 0 exhaust; the valve's command once it
has held for the dead time)."""
SPOOL_PENDING = 2
"""Offset of the time the valve's command has differed from the spool's command [s] (0: they agree)."""
SPOOL_SLOTS = 1
"""Size of the proportional spool's block (its position x in [-1, 1]), inserted just before p1.
A proportional spool has its own dynamics, so valve dynamics and a spool never come together
(:class:`~pneumarm.actuator.parameters.ActuatorParameters` refuses valve dynamics on any circuit
but the paper's)."""


def activation_size(thermal_model: str, leakage: bool = False, valve_dynamics: bool = False,
                    spool: bool = False) -> int:
    """``actdim`` of an actuator with ``thermal_model`` ("polytropic" or "energy") and its extension blocks."""
    return (_SIZES[thermal_model] + (LEAKAGE_SLOTS if leakage else 0)
            + (VALVE_DYNAMICS_SLOTS if valve_dynamics else 0) + (SPOOL_SLOTS if spool else 0))


def pressure_slot(thermal_model: str, leakage: bool = False, valve_dynamics: bool = False,
                  spool: bool = False) -> int:
    """Slot of the chamber pressure p1 [Pa]: the last one."""
    return activation_size(thermal_model, leakage, valve_dynamics, spool) - 1


def spool_slot(thermal_model: str, leakage: bool = False) -> int:
    """Slot of the proportional spool's position x: just before p (after the leakage block, if any)."""
    return activation_size(thermal_model, leakage) - 1


def leakage_slot(thermal_model: str) -> int:
    """First slot of the leakage block: where p1 sits without it."""
    return _SIZES[thermal_model] - 1


def valve_dynamics_slot(thermal_model: str, leakage: bool = False) -> int:
    """First slot of the valve-dynamics block: after the base slots and the leakage block."""
    return _SIZES[thermal_model] - 1 + (LEAKAGE_SLOTS if leakage else 0)


PNEUMATIC_TAG = 7.3716e17
"""Marker in ``actuator_dynprm[:, DYN_TAG]`` that identifies a pneumarm actuator."""

# dynprm: tag, thermal model, D1 [m^3/m], V0 [m^3], gear q_ref [m], n [-], gamma [-], R [J/(kg K)],
# p10 [Pa] and T10 [K] of the polytropic law.
DYN_TAG, DYN_THERMAL, DYN_D1, DYN_V0, DYN_LREF, DYN_N, DYN_GAMMA, DYN_R, DYN_P_REF, DYN_T_REF = range(10)
# gainprm: the valve model's code (pneumarm.actuator.valves), its VALVE_SLOTS own parameters, supply ps1 [Pa],
# supply temperature Ts [K], PWM carrier period [s].
GAIN_VALVE = 0
GAIN_VALVE_FIRST = 1
VALVE_SLOTS = 6
"""Number of gainprm slots a valve model may fill with its own parameters (the kernel hands them
to the model's flow law as a tuple of this length)."""
GAIN_PS1, GAIN_TS, GAIN_PERIOD = range(GAIN_VALVE_FIRST + VALVE_SLOTS, GAIN_VALVE_FIRST + VALVE_SLOTS + 3)
# biasprm: D2 [m^3/m], ps2 [Pa], p4 [Pa], h A [W/K], Fs - Fc [N], v_s [m/s], r_c, k_n, K of
# eq 4 (derived from gamma and R once at packing), and the PWM edge placement (EDGES_*; the last
# free slot: dynprm and gainprm are full).
BIAS_D2, BIAS_PS2, BIAS_P4, BIAS_HA, BIAS_STICTION_EXCESS, BIAS_STICTION_VELOCITY, BIAS_RC, BIAS_KN, \
    BIAS_K, BIAS_PWM_EDGES = range(10)
THERMAL_POLYTROPIC, THERMAL_ENERGY = 0.0, 1.0
"""Codes of the thermal models in ``dynprm[DYN_THERMAL]``."""
EDGES_STEP, EDGES_EXACT = 0.0, 1.0
"""Codes of ``ActuatorParameters.pwm_edges`` in ``biasprm[BIAS_PWM_EDGES]`` ("step", "exact")."""

# user (actuator_user): the extensions; see the module docstring for the blocks.
USER_SIZE = 38
"""``nuser_actuator`` of a model pneumarm loads."""
USER_LAYOUT = 1.0
"""Marker in ``actuator_user[:, USER_TAG]``: the row follows this layout."""
USER_TAG = 0
# Leakage: law, seal (chamber 1 -> chamber 2) and vent (chamber 1 -> atmosphere) sizes (laminar:
# conductance in [m^3/(s Pa)]; orifice: effective area Cd*A in [m^2]), first act slot of the block.
USER_LEAK, USER_LEAK_SEAL, USER_LEAK_VENT, USER_LEAK_ACT = range(1, 5)
LEAKAGE_OFF, LEAKAGE_LAMINAR, LEAKAGE_ORIFICE = 0.0, 1.0, 2.0
# Friction: law, break-away = frictionloss [N], sliding Fc [N], Stribeck excess Fs - Fc [N], v_s [m/s],
# delta [-], viscous b [N s/m], pressure coefficients of chambers 1 and 2 [N/Pa] (all scaled per run).
(USER_FRICTION, USER_FRICTION_BREAKAWAY, USER_FRICTION_SLIDING, USER_FRICTION_EXCESS, USER_FRICTION_VELOCITY,
 USER_FRICTION_DELTA, USER_FRICTION_VISCOUS, USER_FRICTION_P1, USER_FRICTION_P2) = range(5, 14)
FRICTION_OFF, FRICTION_VARYING = 0.0, 1.0
# Valve dynamics: law, opening and closing dead times [s], opening and closing travel times [s]
# (linear: a full stroke; lag: the time constant), closed-port leakage [-] (a closed port passes
# this fraction of its open flow), first act slot of the block. Slot 21 is kept for it.
(USER_VALVE_DYN, USER_VALVE_DYN_OPEN_DEAD, USER_VALVE_DYN_CLOSE_DEAD, USER_VALVE_DYN_OPEN_TRAVEL,
 USER_VALVE_DYN_CLOSE_TRAVEL, USER_VALVE_DYN_LEAK, USER_VALVE_DYN_ACT) = range(14, 21)
VALVE_DYNAMICS_OFF, VALVE_DYNAMICS_LINEAR, VALVE_DYNAMICS_LAG = 0.0, 1.0, 2.0

# Circuit (slots 26-31): the chamber's circuit code (CIRCUIT_CODES; 0: the paper's, every other
# slot then unused), its valve's rest position while the PWM is off (REST_*), the proportional
# spool's bandwidth f_b [Hz] (0: an on-off valve), its overlap [-] (the fraction of the stroke
# that passes no air), its leakage [-] (the fraction of the full opening that stays open at the
# centre) and the act slot of its position x.
(USER_CIRCUIT, USER_CIRCUIT_REST, USER_CIRCUIT_BANDWIDTH, USER_CIRCUIT_OVERLAP, USER_CIRCUIT_LEAKAGE,
 USER_CIRCUIT_ACT) = range(26, 32)
CIRCUIT_PAPER = 0.0
CIRCUIT_CODES = {"paper": CIRCUIT_PAPER, "two_3way": 1.0, "closed_center_53": 2.0, "four_22": 3.0,
                 "proportional_53": 4.0}
"""Codes of the valve circuits in ``actuator_user[:, USER_CIRCUIT]``."""
REST_EXHAUST, REST_CLOSED = 0.0, 1.0
"""Codes of a valve's rest position (its PWM off): chamber to exhaust, or every port closed."""
CHAMBER2_SUFFIX = ".chamber2"
"""Name suffix of the actuator of chamber 2 a circuit with two pressures adds to a joint."""

# Tube (slots 32-35): law (TUBE_ON: a line between the valve and chamber 1), the coefficients of its
# resistance p_in^2 - p_out^2 = a T mdot (laminar, a [Pa^2 s/(kg K)]) and = b T mdot^1.75 (turbulent,
# b [Pa^2 s^1.75/(kg^1.75 K)]) at the inlet gas temperature T [K], and the crossover
# (p_in^2 - p_out^2)/T [Pa^2/K] where the two meet (docs/physics.md, "Tubes").
USER_TUBE, USER_TUBE_LAMINAR, USER_TUBE_TURBULENT, USER_TUBE_CROSSOVER = range(32, 36)
TUBE_OFF, TUBE_ON = 0.0, 1.0

# Seal coupling (slots 36-37): where the seal leak goes (SEAL_*) and the actuator index of the
# joint's other chamber (two-pressure circuits with a seal leak; docs/physics.md, "Leakage").
USER_SEAL, USER_SEAL_PEER = range(36, 38)
SEAL_ACCUMULATOR, SEAL_TO_PEER, SEAL_FROM_PEER = 0.0, 1.0, 2.0
"""Codes of ``actuator_user[:, USER_SEAL]``: the seal leak flows into chamber 2's accumulator (at ps2
and Ts; the paper's circuit), from this chamber 1 into its peer's state, or from the peer's chamber 1
into this chamber 2."""

# Shared supply: membership (SUPPLY_OWN: the joint's own fixed supply at its supply_pressure;
# SUPPLY_MEMBER: its valve is fed by a reservoir through the joint's own regulator), the absolute act
# address of the reservoir's pressure p_r and the reservoir actuator's index.
USER_SUPPLY, USER_SUPPLY_ACT, USER_SUPPLY_ACTUATOR = range(22, 25)
SUPPLY_OWN, SUPPLY_MEMBER = 0.0, 1.0

# The reservoir actuator: its act block and its dynprm slots.
RESERVOIR_SIZE = 3
"""``actdim`` of a reservoir."""
RESERVOIR_DELIVERED = 0
"""Slot of the mass the regulator has delivered into the reservoir since reset [kg]."""
RESERVOIR_DRAWN = 1
"""Slot of the mass the members have drawn from the reservoir since reset [kg]."""
RESERVOIR_PRESSURE = 2
"""Slot of the reservoir pressure p_r [Pa]."""
SUPPLY_TAG = 7.3717e17
"""Marker in ``actuator_dynprm[:, DYN_TAG]`` of a reservoir."""
# dynprm of a reservoir: tag, volume V [m^3], set point p_set [Pa], flow limit q_max [kg/s],
# proportional band [Pa], gas constant R [J/(kg K)], temperature T [K].
(_SUPPLY_TAG_SLOT, SUPPLY_VOLUME, SUPPLY_SET_PRESSURE, SUPPLY_FLOW_LIMIT, SUPPLY_BAND, SUPPLY_GAS_CONSTANT,
 SUPPLY_TEMPERATURE) = range(7)
