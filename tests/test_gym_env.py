"""Gymnasium wrappers: spaces and dtypes, same-step autoreset, seeding, gymnasium's env checker, SB3 TD3."""

from __future__ import annotations

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from uavjax.config import override  # noqa: E402
from uavjax.env.observation import OBS_SLICES  # noqa: E402
from uavjax.env.tracking import TrackingEnv  # noqa: E402
from uavjax.interop.gym_env import TrackingGymEnv, TrackingVectorEnv, sb3_vec_env  # noqa: E402
from uavjax.presets import preset  # noqa: E402

NUM_ENVS = 4
EPISODE_STEPS = 10  # 0.4 s at the 25 Hz policy rate


@pytest.fixture(scope="module")
def env():
    return TrackingEnv(override(preset("tiny"), {"env": {"episode_seconds": 0.4, "lost_seconds": 10.0}}))


@pytest.fixture(scope="module")
def venv(env):
    return TrackingVectorEnv(NUM_ENVS, env=env)


def test_spaces_shapes_and_dtypes(venv):
    assert venv.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.SAME_STEP
    assert isinstance(venv, gymnasium.vector.VectorEnv)
    assert venv.single_observation_space.shape == (13,) and venv.single_action_space.shape == (2,)
    assert venv.observation_space.shape == (NUM_ENVS, 13) and venv.action_space.shape == (NUM_ENVS, 2)
    np.testing.assert_array_equal(venv.single_action_space.low, -1.0)
    obs, infos = venv.reset(seed=0)
    assert obs.dtype == np.float32 and obs in venv.observation_space and infos == {}
    obs, rewards, terminations, truncations, infos = venv.step(venv.action_space.sample())
    assert obs.shape == (NUM_ENVS, 13) and obs.dtype == np.float32 and obs in venv.observation_space
    assert rewards.shape == (NUM_ENVS,) and np.issubdtype(rewards.dtype, np.floating) and np.all(np.isfinite(rewards))
    assert terminations.dtype == np.bool_ and truncations.dtype == np.bool_
    assert infos["image_error"].shape == (NUM_ENVS,)


def test_same_step_autoreset_returns_the_next_episode_and_the_final_obs(venv):
    venv.reset(seed=1)
    action = np.full((NUM_ENVS, 2), 0.25, np.float32)
    for step in range(1, EPISODE_STEPS + 2):
        obs, _, terminations, truncations, infos = venv.step(action)
        if step < EPISODE_STEPS:
            assert not (terminations | truncations).any() and "final_obs" not in infos
        elif step == EPISODE_STEPS:  # time limit: truncated, not terminated
            assert truncations.all() and not terminations.any() and infos["_final_obs"].all()
            # final_obs is the last step's observation (it saw the action), obs the fresh episode's first
            np.testing.assert_allclose(infos["final_obs"][:, OBS_SLICES["previous_action"]], 0.25)
            np.testing.assert_array_equal(obs[:, OBS_SLICES["previous_action"]], 0.0)
            np.testing.assert_array_equal(obs[:, OBS_SLICES["velocity"]], 0.0)
        else:  # the new episode goes on
            assert not (terminations | truncations).any()
            np.testing.assert_allclose(obs[:, OBS_SLICES["previous_action"]], 0.25)


def _rollout(venv, seed, steps=3):
    obs, _ = venv.reset(seed=seed)
    trace = [obs]
    for k in range(steps):
        trace += list(venv.step(np.full((NUM_ENVS, 2), 0.1 * k, np.float32))[:2])
    return trace


def test_seeding_is_deterministic(venv):
    for a, b in zip(_rollout(venv, 3), _rollout(venv, 3)):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(_rollout(venv, 3)[0], _rollout(venv, 4)[0])
    obs, _ = venv.reset(seed=[5, 5, 6, 6])  # one seed per env
    np.testing.assert_array_equal(obs[0], obs[1])
    assert not np.array_equal(obs[0], obs[2])
    with pytest.raises(ValueError):
        venv.reset(seed=[1, 2])


def test_reset_mask_resets_only_the_chosen_envs(venv):
    venv.reset(seed=2)
    before, *_ = venv.step(np.full((NUM_ENVS, 2), 0.5, np.float32))
    obs, _ = venv.reset(seed=9, options={"reset_mask": [True, False, False, True]})
    np.testing.assert_array_equal(obs[[0, 3]][:, OBS_SLICES["previous_action"]], 0.0)
    np.testing.assert_array_equal(obs[[1, 2]], before[[1, 2]])


def test_single_env_passes_gymnasium_env_checker(env):
    from gymnasium.utils.env_checker import check_env

    single = TrackingGymEnv(env=env)
    check_env(single, skip_render_check=True)
    obs, _ = single.reset(seed=0)
    assert obs in single.observation_space
    for _ in range(EPISODE_STEPS):
        obs, reward, terminated, truncated, _ = single.step(single.action_space.sample())
    assert truncated and not terminated and isinstance(reward, float)


def test_sb3_td3_trains_a_few_hundred_steps_on_the_vector_env(venv):
    sb3 = pytest.importorskip("stable_baselines3", reason="needs the sb3 extra (torch), not installed in CI")
    from stable_baselines3.common.vec_env import VecMonitor

    vec = VecMonitor(sb3_vec_env(venv))
    vec.seed(0)
    model = sb3.TD3("MlpPolicy", vec, learning_starts=40, batch_size=32, train_freq=1, gradient_steps=1,
                    policy_kwargs={"net_arch": [32, 32]}, seed=0, device="cpu")
    model.learn(total_timesteps=300)
    assert model.num_timesteps >= 300
    assert len(model.ep_info_buffer) >= NUM_ENVS  # episodes ended and were reset through the adapter
    assert all(info["l"] == EPISODE_STEPS for info in model.ep_info_buffer)
    buffer = model.replay_buffer
    assert buffer.size() * NUM_ENVS >= 300 and np.isfinite(buffer.next_observations[:buffer.size()]).all()
    assert buffer.timeouts[:buffer.size()].any()  # truncations are stored as timeouts (bootstrapped)
    action, _ = model.predict(vec.reset(), deterministic=True)
    assert action.shape == (NUM_ENVS, 2) and np.all(np.abs(action) <= 1.0)


def test_gymnasium_episode_statistics_wrapper_reads_the_autoreset_mode(venv):
    envs = gymnasium.wrappers.vector.RecordEpisodeStatistics(venv)
    envs.reset(seed=0)
    for _ in range(2 * EPISODE_STEPS):
        _, rewards, _, truncations, infos = envs.step(np.zeros((NUM_ENVS, 2), np.float32))
    assert truncations.all() and infos["_episode"].all()
    np.testing.assert_array_equal(infos["episode"]["l"], EPISODE_STEPS)  # same-step: no step lost to the reset
    assert list(envs.length_queue) == [EPISODE_STEPS] * 2 * NUM_ENVS
