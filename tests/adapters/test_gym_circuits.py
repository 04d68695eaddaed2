"""The Gym environments on valve circuits beyond the paper's: the action commands every valve of a joint."""

from __future__ import annotations

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium import spaces  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402
from gymnasium.vector import AutoresetMode, SyncVectorEnv  # noqa: E402

from pneumarm.adapters.gym_env import PneumaticArmEnv  # noqa: E402
from pneumarm.adapters.gym_vector_env import PneumaticArmVectorEnv  # noqa: E402
from pneumarm.errors import ParameterError  # noqa: E402
from tests.adapters.test_gym_vector_env import assert_same_info, assert_same_step  # noqa: E402

DURATION = 0.1


def circuit_env(kind: str, duration: float = 2.0, model: str = "single_axis", joint: str = "extend"
                ) -> PneumaticArmEnv:
    return PneumaticArmEnv(model, episode_duration=duration, assignments=[f"{joint}.circuit.kind={kind}"])


def test_the_paper_circuit_keeps_its_spaces():
    env = PneumaticArmEnv("single_axis", episode_duration=DURATION)
    try:
        assert not env.valve_commands and env.circuits == ("paper",)
        assert env.action_space == spaces.Box(0.0, 1.0, (1,), np.float32)
        assert set(env.observation_space.spaces) == {"position", "velocity", "pressure", "target"}
    finally:
        env.close()


@pytest.mark.parametrize("kind, low, high", [
    ("closed_center_53", [[-1.0, -1.0]], [[1.0, 1.0]]),
    ("proportional_53", [[-1.0, -1.0]], [[1.0, 1.0]]),
    ("two_3way", [[0.0, 0.0]], [[1.0, 1.0]]),
    ("four_22", [[-1.0, -1.0]], [[1.0, 1.0]]),
])
def test_the_action_space_follows_the_circuit_and_the_checker_passes(kind, low, high):
    env = circuit_env(kind)
    try:
        assert env.valve_commands and env.circuits == (kind,)
        assert env.action_space == spaces.Box(np.array(low, np.float32), np.array(high, np.float32), (1, 2),
                                              np.float32)
        assert "pressure2" in env.observation_space.spaces
        check_env(env, skip_render_check=True)
    finally:
        env.close()


def test_a_mixed_arm_commands_each_joint_by_its_circuit():
    """mm2_arm with four 2/2 valves on lift only: the other rows are duties (column 1 unused)."""
    env = circuit_env("four_22", 0.2, model="mm2_arm", joint="lift")
    try:
        lift = env.joints.index("lift")
        box = env.action_space
        assert box.shape == (len(env.joints), 2)
        for j in range(len(env.joints)):
            expected = ([-1.0, -1.0], [1.0, 1.0]) if j == lift else ([0.0, 0.0], [1.0, 1.0])
            np.testing.assert_array_equal(box.low[j], expected[0])
            np.testing.assert_array_equal(box.high[j], expected[1])
        observation, _ = env.reset(seed=0)
        regulated = [env._sim.pneumatic.parameters[j].regulated_pressure for j in env.joints]
        others = [j for j in range(len(env.joints)) if j != lift]
        np.testing.assert_array_equal(observation["pressure2"][others], np.float32(regulated)[others])
        check_env(env, skip_render_check=True)
    finally:
        env.close()


def test_the_action_drives_both_chambers():
    """A closed-centre spool: +1 fills chamber 1 and vents chamber 2, -1 the reverse."""
    env = circuit_env("closed_center_53")
    try:
        observation, _ = env.reset(seed=1)
        p1, p2 = observation["pressure"][0], observation["pressure2"][0]
        observation, *_ = env.step(np.array([[1.0, 0.0]], np.float32))
        assert observation["pressure"][0] > p1 and observation["pressure2"][0] < p2
        p1, p2 = observation["pressure"][0], observation["pressure2"][0]
        observation, *_ = env.step(np.array([[-1.0, 0.0]], np.float32))
        assert observation["pressure"][0] < p1 and observation["pressure2"][0] > p2
    finally:
        env.close()


def test_a_column_the_circuit_does_not_read_is_ignored():
    """Chamber 2 of a 5/3 spool follows chamber 1: column 1 of the action changes nothing."""
    results = []
    for second in (0.0, 0.9):
        env = circuit_env("closed_center_53")
        try:
            env.reset(seed=2)
            results.append([env.step(np.array([[u, second]], np.float32))[0] for u in (0.7, -0.4, 0.0)])
        finally:
            env.close()
    for a, b in zip(*results, strict=True):
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])


def test_bad_valve_commands_name_the_joint_and_circuit():
    env = circuit_env("closed_center_53")
    try:
        env.reset(seed=0)
        message = r"action\[0, 1\] = 1.5 \(joint 'extend', circuit 'closed_center_53'\)"
        with pytest.raises(ParameterError, match=message):
            env.step(np.array([[0.2, 1.5]], np.float32))
        with pytest.raises(ParameterError, match=r"action\[0, 0\] = nan"):
            env.step(np.array([[np.nan, 0.0]], np.float32))
        with pytest.raises(ParameterError, match=r"shape \(1,\) must be \(1, 2\)"):
            env.step(np.array([0.5], np.float32))
    finally:
        env.close()
    with pytest.raises(ParameterError, match="only model parameters"):
        PneumaticArmEnv("single_axis", assignments=["control_period=0.002"])
    with pytest.raises(ParameterError, match="no such key"):
        PneumaticArmEnv("single_axis", assignments=["extend.circuit.kinds=four_22"])


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_the_vector_environment_equals_single_environments_on_a_circuit(mode):
    def single() -> PneumaticArmEnv:
        return circuit_env("four_22", DURATION)

    ours = PneumaticArmVectorEnv(3, "single_axis", episode_duration=DURATION, threads=2, autoreset_mode=mode,
                                 assignments=["extend.circuit.kind=four_22"])
    theirs = SyncVectorEnv([single, single, single], autoreset_mode=mode)
    try:
        assert ours.action_space == theirs.action_space and ours.action_space.shape == (3, 1, 2)
        assert ours.observation_space == theirs.observation_space
        a, b = ours.reset(seed=[4, 9, 2]), theirs.reset(seed=[4, 9, 2])
        for key in b[0]:
            np.testing.assert_array_equal(a[0][key], b[0][key])
        assert_same_info(a[1], b[1])
        resets = 0
        for actions in np.random.default_rng(5).uniform(-1.0, 1.0, (13, 3, 1, 2)).astype(np.float32):
            step = ours.step(actions)
            assert_same_step(step, theirs.step(actions))
            resets += int(np.sum(step[3]))
        assert resets == 6
        with pytest.raises(ParameterError, match="every valve command"):
            ours.step(np.zeros((3, 1), np.float32))
    finally:
        ours.close()
        theirs.close()
