"""The Gymnasium environment: the environment checker passes, seeded resets repeat, an episode runs."""

from __future__ import annotations

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from pneumarm.adapters.gym_env import ENV_IDS, PneumaticArmEnv  # noqa: E402
from pneumarm.errors import ParameterError  # noqa: E402


@pytest.fixture(scope="module")
def env():
    environment = PneumaticArmEnv("mm2_arm", episode_duration=0.2)
    yield environment
    environment.close()


def test_the_environment_checker_passes(env):
    check_env(env, skip_render_check=True)


def test_registered_ids_make_the_environment():
    assert set(ENV_IDS) <= set(gymnasium.registry)
    made = gymnasium.make("pneumarm/SingleAxis-v0", episode_duration=0.1)
    try:
        observation, _ = made.reset(seed=1)
        assert made.unwrapped.joints == ("extend",)
        assert made.action_space.shape == (1,) and observation["pressure"].shape == (1,)
    finally:
        made.close()


def rollout(env, seed: int, steps: int = 5):
    observation, _ = env.reset(seed=seed)
    trace = [observation]
    actions = np.random.default_rng(seed).uniform(0.0, 1.0, (steps, len(env.joints))).astype(np.float32)
    rewards = []
    for action in actions:
        observation, reward, terminated, truncated, _ = env.step(action)
        trace.append(observation)
        rewards.append(reward)
    return trace, rewards


def test_seeded_resets_are_reproducible(env):
    first, rewards_first = rollout(env, 7)
    second, rewards_second = rollout(env, 7)
    for a, b in zip(first, second, strict=True):
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])
    assert rewards_first == rewards_second
    other, _ = rollout(env, 8, steps=0)
    assert not np.array_equal(other[0]["target"], first[0]["target"])


def test_an_episode_runs_to_truncation_and_rewards_tracking(env):
    observation, info = env.reset(seed=3, options={"target": {"lift": 0.12}})
    assert observation["target"][env.joints.index("lift")] == pytest.approx(0.12)
    assert info["time"] == 0.0
    assert env.observation_space.contains(observation)
    steps, truncated = 0, False
    hold = np.full(len(env.joints), 0.5, dtype=np.float32)
    while not truncated:
        observation, reward, terminated, truncated, info = env.step(hold)
        assert not terminated and reward <= 0.0
        assert env.observation_space.contains(observation)
        steps += 1
    assert steps == round(0.2 / env.action_period)
    assert info["time"] == pytest.approx(0.2)
    # Units: pressures are absolute [Pa] between atmosphere and supply.
    assert np.all(observation["pressure"] > 0.9e5) and np.all(observation["pressure"] <= env.supply_pressure + 1.0)
    # The reward measures tracking: zero error gives 0, and it falls as the error grows.
    position = observation["position"].astype(np.float64)
    env.target = position.copy()
    _, on_target, *_ = env.step(hold)
    assert on_target > -1e-3
    lift = env.joints.index("lift")
    supply_up = hold.copy()
    supply_up[lift] = 1.0
    observation, _ = env.reset(seed=4, options={"target": {"lift": float(env.position_range[lift, 1])}})
    start_error = abs(observation["target"][lift] - observation["position"][lift])
    for _ in range(10):
        observation, *_ = env.step(supply_up)
    assert abs(observation["target"][lift] - observation["position"][lift]) < start_error  # the lift rises


def test_bad_actions_and_options_are_reported(env):
    env.reset(seed=0)
    with pytest.raises(ParameterError, match=r"\[0, 1\]"):
        env.step(np.full(len(env.joints), 1.5, dtype=np.float32))
    with pytest.raises(ParameterError, match="shape"):
        env.step(np.zeros(2, dtype=np.float32))
    with pytest.raises(ParameterError, match="must be one of"):
        env.reset(options={"target": {"elbow": 0.0}})
    with pytest.raises(ParameterError, match="action_period"):
        PneumaticArmEnv("single_axis", action_period=0.0105)
