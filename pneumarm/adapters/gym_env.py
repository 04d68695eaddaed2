"""A Gymnasium environment of a pneumatic arm: valve duties in, joint state and pressures out.

Install the extra (``pip install "pneumarm[gym]"``); importing this module registers
``pneumarm/MM2Arm-v0`` (the five-joint mm2_arm) and ``pneumarm/SingleAxis-v0``::

    import gymnasium
    env = gymnasium.make("pneumarm.adapters.gym_env:pneumarm/MM2Arm-v0")   # imports this module first
    observation, info = env.reset(seed=0)
    observation, reward, terminated, truncated, info = env.step(env.action_space.sample())

Spaces (per pneumatic joint, in the model's joint order :attr:`PneumaticArmEnv.joints`):

- action: ``Box(0, 1, (n,), float32)``: the PWM duty of each joint's valve (share of each PWM
  period with chamber 1 on the supply), held for one agent step (``action_period``, default
  20 ms, an integer number of control periods). An action outside [0, 1] is an error (use
  ``gymnasium.wrappers.ClipAction`` for policies that exceed it).
- observation: a ``Dict`` of float32 boxes: ``position`` [m | rad] (true joint positions; the box
  is the joint range, :attr:`PneumaticArmEnv.position_range`, plus a tenth of the travel either
  side, as MuJoCo's limits are soft), ``velocity`` [m/s | rad/s] (unbounded), ``pressure``
  (chamber 1, absolute) [Pa] in [0, 2 x supply], ``target`` [m | rad] within the joint range.
- with a valve circuit beyond the paper's on some joint (docs/physics.md, "Valve circuits"; chosen
  with ``assignments=["extend.circuit.kind=closed_center_53"]``, the ``--set`` keys): the action is
  ``Box(low, high, (n, 2), float32)``, every valve command of each joint as a controller with
  ``valve_commands = True`` writes it (docs/controllers.md): row j is joint j, column 0 chamber 1's
  command, column 1 chamber 2's; both columns are bounded by the circuit's range (``COMMAND_RANGES``:
  [0, 1] for ``paper`` and ``two_3way``, [-1, 1] for the others), and column 1 is ignored where the
  circuit does not read it (``paper``, and ``closed_center_53`` and ``proportional_53``, whose one
  spool ties chamber 2 to chamber 1). The observation gains ``pressure2`` [Pa] in [0, 2 x supply]: chamber 2's
  pressure (the regulated one on a paper joint). A model on the paper's circuit keeps the spaces above.
- reward: ``-sum_j ((x_j - target_j) / span_j)^2`` with ``span_j`` the joint's range of
  travel: 0 on target, about -n/10 when every joint is a third of its travel away.
- episode: a random target per joint, uniform over the middle 80 % of its travel, drawn from
  ``reset(seed=...)`` (or ``options={"target": {joint: value}}``); the arm starts at its ``home``
  keyframe. No terminal state; truncated after ``episode_duration`` [s] of simulated time.

``gymnasium.make_vec(id, num_envs=N)`` gives N arms stepped together in threads
(:class:`pneumarm.adapters.gym_vector_env.PneumaticArmVectorEnv`, ``docs/learning.md``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from numba import njit

from pneumarm import _validate as v
from pneumarm.control.protocol import CHAMBER2_COMMANDED, COMMAND_RANGES, Measurement, Plant, Reference
from pneumarm.errors import ParameterError
from pneumarm.model.loader import PneumaticModel, load_model
from pneumarm.simulation.native_loop import NativeKernel
from pneumarm.simulation.simulator import Simulator

__all__ = ["ENV_IDS", "DutyInput", "PneumaticArmEnv", "ValveInput", "register_envs"]

ENV_IDS = {"pneumarm/MM2Arm-v0": "mm2_arm", "pneumarm/SingleAxis-v0": "single_axis"}
"""Registered environment ids and the model each one simulates."""
TARGET_SHARE = 0.8  # targets are drawn from the middle 80 % of each joint's travel
POSITION_SLACK = 0.1  # share of a joint's travel the position box extends beyond each limit


class DutyInput:
    """A :class:`~pneumarm.control.protocol.Controller` that applies the duties it is given (the agent's action)."""

    name = "external_duty"

    def __init__(self) -> None:
        self.command = np.zeros(0)

    def reset(self, plant: Plant, measurement: Measurement, reference: Reference, hold_preset: bool) -> None:
        self.command = np.zeros(len(plant.joints))

    def compute(self, time: float, reference: Reference, measurement: Measurement, duty: np.ndarray) -> None:
        duty[:] = self.command

    def native_kernel(self) -> NativeKernel:
        """The compiled law (:mod:`pneumarm.simulation.native_loop`): the duty is the command."""
        return NativeKernel(_external_duty_law, (self.command,))


class ValveInput:
    """A controller with ``valve_commands = True`` that applies the (joints, 2) valve commands it is given."""

    name = "external_valve_commands"
    valve_commands = True

    def __init__(self) -> None:
        self.command = np.zeros((0, 2))

    def reset(self, plant: Plant, measurement: Measurement, reference: Reference, hold_preset: bool) -> None:
        self.command = np.zeros((len(plant.joints), 2))

    def compute(self, time: float, reference: Reference, measurement: Measurement, command: np.ndarray) -> None:
        command[:] = self.command


def _with_assignments(model: str | PneumaticModel, assignments: Sequence[str]) -> PneumaticModel:
    """``model`` (a name, a folder or a loaded model) with the ``--set`` assignments of model parameters applied."""
    loaded = load_model(model) if isinstance(model, str) else model
    if not assignments:
        return loaded
    from pneumarm.experiment.assignments import parse_assignments

    changed, run, cascades, options = parse_assignments(list(assignments), loaded)
    if run or options or cascades != dict(loaded.cascades):
        raise ParameterError(f"PneumaticArmEnv.assignments = {list(assignments)!r}: only model parameters "
                             "(<joint>.<parameter>, scene.<body>.mass, supplies.<name>.<field>) can be set; "
                             "the time steps are the environment's arguments and it has no controller")
    return changed


@njit(cache=True)
def _external_duty_law(time: float, x_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray, mode: np.ndarray,
                       force: np.ndarray, position: np.ndarray, velocity: np.ndarray, pressure: np.ndarray,
                       velocity_raw: np.ndarray, pressure_raw: np.ndarray, inertia: np.ndarray,
                       bias_force: np.ndarray, duty: np.ndarray, state: tuple[np.ndarray]) -> None:
    """:meth:`DutyInput.compute` as a native kernel (``state`` = (command,))."""
    command = state[0]
    for j in range(duty.shape[0]):
        duty[j] = command[j]


class PneumaticArmEnv(gymnasium.Env[dict[str, Any], np.ndarray]):
    """A pneumatic arm whose valves the agent drives by their PWM duties (see the module docstring).

    Args:
        model: A shipped model name (``"mm2_arm"``, ``"single_axis"``), a model folder or a loaded
            :class:`~pneumarm.model.loader.PneumaticModel`.
        action_period: Agent step in [s]: the duty is held this long; an integer multiple of
            ``control_period``.
        control_period: Period in [s] at which the simulator applies the duty (the PWM cascade's
            control period); an integer multiple of the model's physics step.
        episode_duration: Simulated time per episode in [s].
        render_mode: None or ``"rgb_array"`` (an offscreen MuJoCo picture, 640x480).
        assignments: ``--set`` assignments of model parameters (``pneumarm list --parameters MODEL``),
            e.g. ``["extend.circuit.kind=four_22"]``: a valve circuit beyond the paper's changes the
            action space (the module docstring).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, model: str | PneumaticModel = "mm2_arm", *, action_period: float = 0.02,
                 control_period: float = 1e-3, episode_duration: float = 5.0, render_mode: str | None = None,
                 assignments: Sequence[str] = ()) -> None:
        v.positive("PneumaticArmEnv", "episode_duration", episode_duration)
        self.steps_per_action = v.integer_multiple("PneumaticArmEnv", "action_period", action_period,
                                                   "control_period", control_period)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ParameterError(f"PneumaticArmEnv.render_mode = {render_mode!r}: must be None or 'rgb_array'")
        self.render_mode = render_mode
        self.action_period = action_period
        self.episode_duration = episode_duration
        loaded = _with_assignments(model, assignments)
        self.circuits: tuple[str, ...] = loaded.circuits or tuple("paper" for _ in loaded.joints)
        """Valve circuit of each joint (docs/physics.md, "Valve circuits")."""
        self.valve_commands = any(circuit != "paper" for circuit in self.circuits)
        """True if the action is every valve command of each joint, (n, 2) (a circuit beyond the paper's)."""
        self._input: DutyInput | ValveInput = ValveInput() if self.valve_commands else DutyInput()
        self._sim = Simulator(loaded, self._input, control_period=control_period)
        pneumatic = self._sim.pneumatic
        self.joints: tuple[str, ...] = pneumatic.joints
        m = self._sim.model
        jids = [m.joint(j).id for j in self.joints]
        self.position_range = np.array([m.jnt_range[j] for j in jids], dtype=np.float64)
        if np.any(self.position_range[:, 1] <= self.position_range[:, 0]):
            raise ParameterError(f"model {pneumatic.name!r}: every pneumatic joint needs a joint range "
                                 "(the targets are drawn from it)")
        self._span = self.position_range[:, 1] - self.position_range[:, 0]
        n = len(self.joints)
        supply = np.array([pneumatic.parameters[j].supply_pressure for j in self.joints])
        # MuJoCo's joint limits are soft: leave a tenth of the travel either side for penetration.
        slack = POSITION_SLACK * self._span
        self.action_space = spaces.Box(0.0, 1.0, (n,), np.float32)
        if self.valve_commands:
            # Both columns take the circuit's range, so every dimension has a span (learning libraries
            # rescale by high - low); a column the circuit does not read is ignored.
            low = np.array([[COMMAND_RANGES[c][0]] * 2 for c in self.circuits], np.float32)
            high = np.array([[COMMAND_RANGES[c][1]] * 2 for c in self.circuits], np.float32)
            self.action_space = spaces.Box(low, high, (n, 2), np.float32)
            self._ignored = np.array([[False, c not in CHAMBER2_COMMANDED] for c in self.circuits])
        chamber2 = {"pressure2": spaces.Box(0.0, (2.0 * supply).astype(np.float32), (n,), np.float32)}
        self.observation_space: spaces.Dict = spaces.Dict({
            "position": spaces.Box((self.position_range[:, 0] - slack).astype(np.float32),
                                   (self.position_range[:, 1] + slack).astype(np.float32), (n,), np.float32),
            "velocity": spaces.Box(-np.inf, np.inf, (n,), np.float32),
            # A chamber fed from the supply stays below it; twice the supply bounds any transient.
            "pressure": spaces.Box(0.0, (2.0 * supply).astype(np.float32), (n,), np.float32),
            "target": spaces.Box(self.position_range[:, 0].astype(np.float32),
                                 self.position_range[:, 1].astype(np.float32), (n,), np.float32),
            **(chamber2 if self.valve_commands else {}),
        })
        self.supply_pressure = supply
        self.target = self._middle()
        self._renderer: Any = None
        self._episode_start = 0.0

    def _middle(self) -> np.ndarray:
        middle: np.ndarray = self.position_range.mean(axis=1)
        return middle

    # --- gymnasium API ---------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: Mapping[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start an episode at the ``home`` keyframe with a new target (seeded by ``seed``).

        Args:
            seed: Seeds the environment's random generator (Gymnasium's convention: only the first
                reset needs one).
            options: ``{"target": {joint: value}}`` fixes some targets in [m | rad] (within the
                joint's range); the others are drawn.
        """
        super().reset(seed=seed)
        low, high = self.position_range[:, 0], self.position_range[:, 1]
        margin = (1.0 - TARGET_SHARE) / 2.0 * self._span
        target = self.np_random.uniform(low + margin, high - margin)
        for joint, value in dict((options or {}).get("target", {})).items():
            if joint not in self.joints:
                raise ParameterError(f"options['target']: {joint!r} must be one of {list(self.joints)}")
            j = self.joints.index(joint)
            v.in_range(f"options['target'][{joint!r}]", "value", float(value), float(low[j]), float(high[j]))
            target[j] = float(value)
        self.target = target
        self._sim.reset()
        self._input.command[:] = 0.0
        self._episode_start = self._sim.time
        return self._observation(), self._info()

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Hold the duties ``action`` for one agent step; return (observation, reward, terminated, truncated, info).

        Raises:
            ParameterError: if the action's shape is not (n,) or a duty is outside [0, 1] or NaN.
        """
        self._input.command[:] = self._checked_action(action, "action")
        for _ in range(self.steps_per_action):
            self._sim.step()
        return self._outcome()

    def _checked_action(self, action: np.ndarray, name: str) -> np.ndarray:
        """``action`` as float64 duties; ParameterError naming ``name`` if its shape or a duty is wrong."""
        duty = np.asarray(action, dtype=np.float64)
        if self.valve_commands:
            return self._checked_commands(duty, name)
        if duty.shape != self.action_space.shape:
            raise ParameterError(f"{name}: shape {duty.shape} must be {self.action_space.shape} "
                                 f"(one duty per joint of {list(self.joints)})")
        if not np.all((duty >= 0.0) & (duty <= 1.0)):
            raise ParameterError(f"{name} = {duty.tolist()}: every duty must be in [0, 1]")
        return duty

    def _checked_commands(self, command: np.ndarray, name: str) -> np.ndarray:
        """Valve commands (n, 2) within each joint's circuit range; ParameterError naming ``name`` and the joint."""
        if command.shape != self.action_space.shape:
            raise ParameterError(f"{name}: shape {command.shape} must be {self.action_space.shape} (every valve "
                                 f"command, chamber 1 and chamber 2, of each joint of {list(self.joints)})")
        box = self.action_space
        assert isinstance(box, spaces.Box)
        low, high = box.low.astype(np.float64), box.high.astype(np.float64)
        bad = np.argwhere(~((command >= low) & (command <= high)))  # NaN is outside too
        if len(bad):
            j, column = (int(i) for i in bad[0])
            raise ParameterError(f"{name}[{j}, {column}] = {float(command[j, column])!r} (joint {self.joints[j]!r}, "
                                 f"circuit {self.circuits[j]!r}): must be in [{low[j, column]:g}, {high[j, column]:g}]")
        return np.where(self._ignored, 0.0, command)

    def _outcome(self) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """(observation, reward, terminated, truncated, info) of the state after an agent step."""
        observation = self._observation()
        error = (observation["position"].astype(np.float64) - self.target) / self._span
        reward = -float(np.sum(error**2))
        elapsed = self._sim.time - self._episode_start
        truncated = elapsed >= self.episode_duration - 1e-9
        return observation, reward, False, bool(truncated), self._info()

    def render(self) -> np.ndarray | None:
        """An RGB picture (480, 640, 3) of the arm with ``render_mode="rgb_array"``, else None."""
        if self.render_mode != "rgb_array":
            return None
        from pneumarm.adapters.render import OffscreenRenderer, default_camera

        if self._renderer is None:
            self._renderer = OffscreenRenderer(self._sim.model, 640, 480, samples=0)
        data = self._sim.data
        image: np.ndarray = self._renderer.render(data, default_camera(self._sim.model, data), shadows=False,
                                                  reflections=False)
        return image

    def close(self) -> None:
        """Release the simulator (and the renderer); idempotent."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self._sim.close()

    # --- helpers --------------------------------------------------------------------------------
    def _observation(self) -> dict[str, np.ndarray]:
        sim = self._sim
        velocity = sim.data.qvel[sim.pneumatic.dof_addresses]
        observation = {"position": sim.joint_positions().astype(np.float32),
                       "velocity": np.asarray(velocity, dtype=np.float32),
                       "pressure": sim.chamber_pressures().astype(np.float32),
                       "target": self.target.astype(np.float32)}
        if self.valve_commands:
            observation["pressure2"] = sim.chamber2_pressures().astype(np.float32)
        return observation

    def _info(self) -> dict[str, Any]:
        positions = self._sim.joint_positions()
        return {"time": self._sim.time - self._episode_start,
                "error": dict(zip(self.joints, (self.target - positions).tolist())),
                "air_consumed_kg": float(np.sum(self._sim.air_consumed())),
                "valve_switches": int(np.sum(self._sim.switches))}


def register_envs() -> None:
    """Register :data:`ENV_IDS` with Gymnasium (done when this module is imported; idempotent)."""
    for env_id, model in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            duration = 5.0 if model == "mm2_arm" else 2.0
            gymnasium.register(env_id, entry_point="pneumarm.adapters.gym_env:PneumaticArmEnv",
                               vector_entry_point="pneumarm.adapters.gym_vector_env:PneumaticArmVectorEnv",
                               kwargs={"model": model, "episode_duration": duration})


register_envs()
