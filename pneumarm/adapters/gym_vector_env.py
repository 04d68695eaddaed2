"""N pneumatic arms of one model as one Gymnasium vector environment, stepped together in threads.

Each arm is a :class:`~pneumarm.adapters.gym_env.PneumaticArmEnv` (its own simulator, random
generator, target and episode clock); the vector environment replaces only how the arms'
physics advances. One :meth:`PneumaticArmVectorEnv.step` holds each arm's duties for one
agent step: a call of the compiled closed loop (:mod:`pneumarm.simulation.native_loop`, the
same PWM latching at carrier starts, valve switch counts and health checks as the Python
loop) per arm, the loop compiled to release the GIL, so a pool of threads steps the arms on
every core at once. Observations, rewards, seeding, spaces and the autoreset modes are those of
``gymnasium.vector.SyncVectorEnv`` over N copies of the single environment, bit for bit::

    import gymnasium
    envs = gymnasium.make_vec("pneumarm.adapters.gym_env:pneumarm/SingleAxis-v0", num_envs=8)
    observations, infos = envs.reset(seed=0)          # arm i is seeded with 0 + i
    observations, rewards, terminated, truncated, infos = envs.step(envs.action_space.sample())

(or ``PneumaticArmVectorEnv(8, "single_axis", episode_duration=2.0)``). ``make_vec`` with
``vectorization_mode="sync"`` gives N separate environments stepped one after another.

A diverged arm (a failed health check, :mod:`pneumarm.simulation.health`) does not stop the
others: its step returns ``truncated`` True and ``infos["failure"]`` (masked by
``infos["_failure"]``) holds the simulator's message; its observation and reward are those of
the state it stopped in. It is reset like any finished episode (autoreset). The single
environment raises :class:`~pneumarm.errors.SimulationError` instead.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from copy import deepcopy
from typing import Any

import mujoco
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space, concatenate, create_empty_array

from pneumarm.adapters.gym_env import PneumaticArmEnv
from pneumarm.errors import ParameterError, SimulationError
from pneumarm.model.loader import PneumaticModel
from pneumarm.simulation import health, native_loop

__all__ = ["PneumaticArmVectorEnv", "default_threads"]


def default_threads() -> int:
    """The cores this process may run on (the default number of stepping threads)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _count(field: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ParameterError(f"PneumaticArmVectorEnv.{field} = {value!r}: must be an integer >= 1")


class _NoRecording:
    """What a chunk of the compiled loop updates of a recording when it records nothing."""

    def __init__(self) -> None:
        self.size = 0
        self._fill = 0
        self.end_time = 0.0
        self.switch_log = None  # no valve-life log: an environment step reports no summary


class PneumaticArmVectorEnv(VectorEnv[dict[str, Any], np.ndarray, np.ndarray]):
    """``num_envs`` arms of one model stepped together (see the module docstring).

    Args:
        num_envs: Number of arms, >= 1.
        model, action_period, control_period, episode_duration, render_mode, assignments: As for
            :class:`~pneumarm.adapters.gym_env.PneumaticArmEnv`, the same for every arm.
        threads: Threads that step the arms (default: the cores this process may use, at most
            ``num_envs``); 1 steps them in the calling thread.
        autoreset_mode: Gymnasium's :class:`~gymnasium.vector.AutoresetMode` (default
            ``NEXT_STEP``, as ``SyncVectorEnv``).
        copy: Return a copy of the batched observation (as ``SyncVectorEnv``'s ``copy``).
    """

    def __init__(self, num_envs: int, model: str | PneumaticModel = "mm2_arm", *, action_period: float = 0.02,
                 control_period: float = 1e-3, episode_duration: float = 5.0, render_mode: str | None = None,
                 threads: int | None = None, autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
                 copy: bool = True, assignments: Sequence[str] = ()) -> None:
        _count("num_envs", num_envs)
        if threads is not None:
            _count("threads", threads)
        try:
            self.autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ParameterError(f"PneumaticArmVectorEnv.autoreset_mode = {autoreset_mode!r}: must be one of "
                                 f"{[mode.value for mode in AutoresetMode]}") from None
        self.num_envs = int(num_envs)
        self.copy = copy
        self.render_mode = render_mode
        self.envs: list[PneumaticArmEnv] = []
        self._pool: ThreadPoolExecutor | None = None
        try:
            for _ in range(self.num_envs):
                self.envs.append(PneumaticArmEnv(model, action_period=action_period, control_period=control_period,
                                                 episode_duration=episode_duration, render_mode=render_mode,
                                                 assignments=assignments))
        except BaseException:
            self.close_extras()
            raise
        first = self.envs[0]
        self.joints = first.joints
        self.steps_per_action = first.steps_per_action
        self.metadata = {**first.metadata, "autoreset_mode": self.autoreset_mode}
        self.spec = None
        self.single_action_space = first.action_space
        self.single_observation_space = first.observation_space
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        # The compiled loop of each arm (None: this arm takes the Python loop, e.g. native=False).
        self._runs: list[native_loop.NativeRun | None] = []
        for env in self.envs:
            run = native_loop.plan(env._sim, None, None)
            if run is not None:
                run.nogil = True
            self._runs.append(run)
        self._no_recording = [_NoRecording() for _ in self.envs]
        count = min(self.num_envs, threads if threads is not None else default_threads())
        self.threads = count
        # Contiguous slices of arms, one per thread; the last slice runs in the calling thread.
        bounds = np.linspace(0, self.num_envs, count + 1).round().astype(int)
        self._slices = [range(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]
        if len(self._slices) > 1:
            self._pool = ThreadPoolExecutor(len(self._slices) - 1, thread_name_prefix="pneumarm-arm")
        self._env_obs: list[Any] = [None] * self.num_envs
        self._observations: Any = create_empty_array(self.single_observation_space, n=self.num_envs, fn=np.zeros)
        self._rewards = np.zeros(self.num_envs, dtype=np.float64)
        self._terminations = np.zeros(self.num_envs, dtype=np.bool_)
        self._truncations = np.zeros(self.num_envs, dtype=np.bool_)
        self._autoreset_envs = np.zeros(self.num_envs, dtype=np.bool_)
        self._failures: list[str | None] = [None] * self.num_envs
        self._stepping = np.ones(self.num_envs, dtype=np.bool_)  # the arms the current step advances

    @property
    def native(self) -> bool:
        """True if every arm steps through the compiled loop (else some take the Python loop)."""
        return all(run is not None for run in self._runs)

    # --- gymnasium API ---------------------------------------------------------------------------
    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Reset the arms (as ``SyncVectorEnv.reset``: an int seeds arm i with ``seed + i``).

        ``options`` go to every arm's reset (``{"target": {joint: value}}``); with
        ``options["reset_mask"]`` (a bool array of shape (num_envs,)) only those arms reset.
        """
        seeds: list[int | None]
        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
        if len(seeds) != self.num_envs:
            raise ParameterError(f"PneumaticArmVectorEnv.reset.seed: {len(seeds)} seeds given, must be "
                                 f"num_envs = {self.num_envs}")
        options = dict(options) if options is not None else None
        mask = np.ones(self.num_envs, dtype=np.bool_)
        if options is not None and "reset_mask" in options:
            mask = np.asarray(options.pop("reset_mask"))
            if mask.shape != (self.num_envs,) or mask.dtype != np.bool_ or not mask.any():
                raise ParameterError(f"options['reset_mask']: a bool array of shape ({self.num_envs},) with at "
                                     f"least one True is needed, got {mask!r}")
        self._terminations[mask] = False
        self._truncations[mask] = False
        self._autoreset_envs[mask] = False
        infos: dict[str, Any] = {}
        for i in np.flatnonzero(mask):
            self._env_obs[i], info = self.envs[i].reset(seed=seeds[i], options=options)
            infos = self._add_info(infos, info, int(i))
        self._observations = concatenate(self.single_observation_space, self._env_obs, self._observations)
        return (deepcopy(self._observations) if self.copy else self._observations), infos

    def step(self, actions: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray,
                                                 dict[str, Any]]:
        """Hold each arm's duties for one agent step (arms due for an autoreset reset instead).

        Raises:
            ParameterError: if ``actions`` is not of shape (num_envs, n) or a duty is outside
                [0, 1] or NaN (every row is checked, also those of arms that reset instead).
        """
        duties = np.asarray(actions, dtype=np.float64)
        if duties.shape != self.action_space.shape:
            per_arm = ("every valve command (n, 2)" if self.envs[0].valve_commands else "one duty per joint")
            raise ParameterError(f"actions: shape {duties.shape} must be {self.action_space.shape} "
                                 f"(num_envs = {self.num_envs} arms of {per_arm} of {list(self.joints)})")
        checked = [env._checked_action(duties[i], f"actions[{i}]") for i, env in enumerate(self.envs)]
        if self.autoreset_mode == AutoresetMode.DISABLED and self._autoreset_envs.any():
            raise ParameterError(f"PneumaticArmVectorEnv.step: arms {np.flatnonzero(self._autoreset_envs).tolist()} "
                                 "finished their episode; with autoreset_mode DISABLED reset them first "
                                 "(reset(options={'reset_mask': ...}))")
        if mujoco.get_mjcb_act_dyn() is None:
            raise RuntimeError("pneumatic actuator callbacks are not installed: the environment is closed "
                               "or something removed MuJoCo's actuator callbacks")
        resetting = self._autoreset_envs.copy() if self.autoreset_mode == AutoresetMode.NEXT_STEP else \
            np.zeros(self.num_envs, dtype=np.bool_)
        for i, env in enumerate(self.envs):
            if not resetting[i]:
                env._input.command[:] = checked[i]
        self._stepping = ~resetting
        self._failures = [None] * self.num_envs
        if self._pool is None:
            self._advance(self._slices[0])
        else:
            futures = [self._pool.submit(self._advance, arms) for arms in self._slices[:-1]]
            self._advance(self._slices[-1])
            for future in futures:
                future.result()
        infos: dict[str, Any] = {}
        for i, env in enumerate(self.envs):
            if resetting[i]:
                self._env_obs[i], info = env.reset()
                self._rewards[i] = 0.0
                self._terminations[i] = self._truncations[i] = False
            else:
                self._env_obs[i], self._rewards[i], self._terminations[i], self._truncations[i], info = env._outcome()
                failure = self._failures[i]
                if failure is not None:
                    self._truncations[i] = True
                    info["failure"] = failure
                if self.autoreset_mode == AutoresetMode.SAME_STEP and (self._terminations[i] or self._truncations[i]):
                    infos = self._add_info(infos, {"final_obs": self._env_obs[i], "final_info": info}, i)
                    self._env_obs[i], info = env.reset()
            infos = self._add_info(infos, info, i)
        self._observations = concatenate(self.single_observation_space, self._env_obs, self._observations)
        self._autoreset_envs = np.logical_or(self._terminations, self._truncations)
        return ((deepcopy(self._observations) if self.copy else self._observations), np.copy(self._rewards),
                np.copy(self._terminations), np.copy(self._truncations), infos)

    def render(self) -> tuple[np.ndarray, ...] | None:
        """Each arm's picture (``render_mode="rgb_array"``), else None."""
        if self.render_mode is None:
            return None
        return tuple(image for image in (env.render() for env in self.envs) if image is not None)

    def close_extras(self, **kwargs: Any) -> None:
        """Stop the threads and release the arms' simulators."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
        for env in self.envs:
            env.close()

    # --- stepping ----------------------------------------------------------------------------------
    def _advance(self, arms: range) -> None:
        """Advance the stepping arms among ``arms`` by one agent step (runs in a worker thread).

        A failed health check is kept as that arm's failure, so the other arms go on.
        """
        periods = self.steps_per_action
        for i in arms:
            if not self._stepping[i]:
                continue
            sim, run = self.envs[i]._sim, self._runs[i]
            try:
                done = 0
                if run is not None:
                    done = run.chunk(0, periods, 1, self._no_recording[i], False)[0]
                # A chunk stops early only if MuJoCo's time is not the predicted one: the Python loop
                # finishes the agent step, as Simulator.run does.
                for _ in range(periods - done):
                    sim.step()
            except SimulationError as error:
                self._failures[i] = str(error)
            # MuJoCo's warnings are collected per thread: hand them to this arm now.
            sim.warnings.extend(health.WarningLog.drain())
