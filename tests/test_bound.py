"""The optimal-control bound (uavjax/evaluation/bound.py): feasibility, never above the PD, storage, bad input."""

import pathlib

import numpy as np
import pytest

from uavjax.evaluation.baselines import classical_policy

from uavjax.config import Config, override
from uavjax.evaluation import bound
from uavjax.evaluation.pd_tuning import scenario_keys

TINY = ["env.episode_seconds=0.4", "bound.iterations=4", "bound.check_every=2"]


def _config(tmp_path, *changes):
    return override(Config(), TINY + [f"bound.store_dir={tmp_path / 'store'}", *changes])


def _fake_result(scenario="fixed", errors=(0.1, 0.2), converged=(True, True), steps=10):
    n = len(errors)
    return {"scenario": scenario, "episodes": n, "bound": np.asarray(errors, np.float64),
            "actions": np.full((n, steps, 2), 0.5, np.float32), "pd_errors": np.asarray([errors]) + 0.05,
            "warm_gains": np.asarray([[12.0, 1.2]], np.float32), "warm_gain_index": np.zeros(n, int),
            "pd_kept": np.zeros(n, bool), "iterations": 4, "relative_improvement": np.full(n, 1e-4),
            "converged": np.asarray(converged), "compile_s": 0.0, "optimise_s": 0.0, "settings": {}}


def test_storage_round_trip_and_key_sensitivity(tmp_path):
    config = _config(tmp_path)
    keys = scenario_keys(config.eval.seed, "fixed", 2)
    assert bound.load_stored_bound(config, "fixed", keys) is None
    bound.store_bound(config, _fake_result(), keys)
    np.testing.assert_array_equal(bound.load_stored_bound(config, "fixed", keys), [0.1, 0.2])
    # anything the bound depends on changes the key: keys, scenario, env, flight, disturbance, randomization
    assert bound.load_stored_bound(config, "fixed", scenario_keys(config.eval.seed + 1, "fixed", 2)) is None
    assert bound.load_stored_bound(config, "square", keys) is None
    for change in ("env.max_speed_m_s=0.8", "flight.velocity_gain=4.0", "disturbance.gust_force_std_n=0.1",
                   "randomization.mass_scale=0.9,1.1", "env.episode_seconds=0.6"):
        assert bound.load_stored_bound(override(config, [change]), "fixed", keys) is None, change
    # ... but not the learner, the reward or the optimiser settings
    for change in ("td3.actor_lr=1e-3", "reward.kind=linear", "bound.iterations=9"):
        assert bound.load_stored_bound(override(config, [change]), "fixed", keys) is not None, change


def test_mjcf_contents_change_the_key(tmp_path):
    source = pathlib.Path(bound.resolve_mjcf(Config().env.mjcf_path))
    copy = tmp_path / "quad.xml"
    copy.write_text(source.read_text())
    config = _config(tmp_path, f"env.mjcf_path={copy}")
    keys = scenario_keys(config.eval.seed, "fixed", 2)
    before = bound.bound_hash(config, "fixed", keys)
    assert before == bound.bound_hash(_config(tmp_path), "fixed", keys)  # same contents, other path: same key
    copy.write_text(source.read_text().replace('mass="0.5"', 'mass="0.55"'))
    assert bound.bound_hash(config, "fixed", keys) != before


def test_store_keeps_the_lower_bound_per_episode(tmp_path):
    config = _config(tmp_path)
    keys = scenario_keys(config.eval.seed, "fixed", 2)
    bound.store_bound(config, _fake_result(errors=(0.1, 0.2)), keys)
    bound.store_bound(config, _fake_result(errors=(0.15, 0.12)), keys)
    np.testing.assert_allclose(bound.load_stored_bound(config, "fixed", keys), [0.1, 0.12])


def test_non_convergence_is_flagged():
    assert bound.summary_row(_fake_result())["flag"] == "ok"
    assert bound.summary_row(_fake_result(converged=(True, False)))["flag"] == "NOT CONVERGED (1 of 2)"


def test_unknown_scenario_is_a_one_line_error(tmp_path, capsys):
    assert bound.main(["--scenarios", "fixed,nowhere", "--episodes", "2", "--gains", "12,1.2",
                       "--store", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: unknown scenario 'nowhere'") and "\n" not in err
    assert not any(tmp_path.iterdir())  # failed before any work


def test_agent_warm_start_needs_a_run(tmp_path, capsys):
    assert bound.main(["--agent", "--episodes", "2", "--gains", "12,1.2", "--store", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "--agent" in err and "--run" in err and "\n" not in err


@pytest.mark.slow
def test_bound_is_feasible_and_never_above_the_pd(tmp_path):
    from uavjax.env.tracking import TrackingEnv

    config = _config(tmp_path, "bound.iterations=6", "bound.learning_rate=0.1")
    env = TrackingEnv(config)
    keys = scenario_keys(config.eval.seed, "fixed", 2)
    gains = np.array([[12.0, 1.2], [1.0, 0.05]], np.float32)
    agent = (lambda params, obs: classical_policy(params, obs), np.array([16.0, 2.7, 1.0], np.float32))  # a PD+FF
    result = bound.compute_bound(env, config, "fixed", keys, gains, warm_actor=agent)
    assert result["pd_errors"].shape == (3, 2)  # the two PDs, then the agent's closed-loop episodes
    assert "agent" in bound.summary_row(result)
    best_pd = result["pd_errors"].min(axis=0)
    assert np.all(result["bound"] <= best_pd)  # exact: the PD's own actions are the fallback
    assert np.mean(result["bound"]) < np.mean(best_pd)  # the optimiser improves on the PD somewhere
    # the reported bound is the error of the actions replayed through env.step, by evaluation's metric
    replayed = bound.replay_error(env, "fixed", result["actions"], keys)
    np.testing.assert_allclose(replayed, result["bound"], atol=1e-5)
    assert result["iterations"] <= 6 and result["relative_improvement"].shape == (2,)
    path = bound.store_bound(config, result, keys)
    assert path.is_file()
    np.testing.assert_allclose(bound.load_stored_bound(config, "fixed", keys), result["bound"])


def test_warm_start_gains_take_pd_and_pd_ff_rows_and_refuse_other_shapes():
    """--gains kp,kd is a PD (kff 0), kp,kd,kff a PD+FF; the config's default PD is always added; else one line."""
    import argparse

    from uavjax.config import Config, ConfigError
    from uavjax.evaluation.bound import warm_start_gains

    config = Config()
    rows = warm_start_gains(argparse.Namespace(gains=["8,1.2", "8,0.8,1"], run=None), None, config)
    np.testing.assert_allclose(rows, [[8, 1.2, 0], [8, 0.8, 1], [config.pd.kp, config.pd.kd, 0]], rtol=1e-6)
    for bad in ("1,2,3,4", "8", "8,nan", "a,b"):
        with pytest.raises(ConfigError, match="kp,kd or kp,kd,kff"):
            warm_start_gains(argparse.Namespace(gains=[bad], run=None), None, config)


def test_time_budget_shortens_the_schedule_to_the_chunks_that_fit(monkeypatch):
    """bound.time_budget_s: the first chunk's time decides how many chunks run, and the step schedule ends with them."""
    import types

    import jax.numpy as jnp

    schedules, clock = [], [0.0]

    def fake_chunk(carry, keys, params, schedule):  # 50 ms (of a fake clock) per chunk of 2 steps, always improving
        clock[0] += 0.05
        schedules.append(float(schedule[2]))
        iteration = carry.iteration + 2
        error = jnp.full(carry.error.shape, 1.0) / (iteration + 1.0)
        return carry.replace(iteration=iteration, error=error, best_error=error)

    monkeypatch.setattr(bound, "compiled_chunk", lambda *args: (fake_chunk, 0.0))
    monkeypatch.setattr(bound, "time", types.SimpleNamespace(perf_counter=lambda: clock[0]))
    settings = override(Config(), ["bound.iterations=20", "bound.check_every=2", "bound.time_budget_s=0.13"]).bound
    found = bound.optimise_actions(None, settings, np.zeros((3, 5, 2), np.float32), None, None)
    assert found["iterations"] == 4  # 0.13 s // 0.05 s per chunk = 2 chunks, not the 10 of bound.iterations
    assert schedules == [20.0, 4.0]  # the cosine decay ends at the shortened total
    unbounded = override(Config(), ["bound.iterations=6", "bound.check_every=2"]).bound
    assert bound.optimise_actions(None, unbounded, np.zeros((3, 5, 2), np.float32), None, None)["iterations"] == 6


def test_the_causal_cut_keeps_every_value_and_stops_the_gradient_of_errors_after_a_jump_into_earlier_actions(tmp_path):
    import jax
    import jax.numpy as jnp

    from uavjax.env.tracking import TrackingEnv
    from uavjax.evaluation.rollout import run_episodes

    config = _config(tmp_path, "env.episode_seconds=0.6", "env.blink_period_s=0.3,0.3")  # a jump at 0.3 s
    env = TrackingEnv(config)
    params = env.make_params(scenario_weights={"blinking": 1.0})
    keys = scenario_keys(config.eval.seed, "blinking", 1)
    actions = jnp.full((1, env.episode_steps, 2), 0.3, jnp.float32)
    jump = env.episode_steps // 2  # the first step that sees the new target (0.3 s at 25 Hz, checked below)

    def loss(actions, cut):
        trace = run_episodes(env, None, None, keys, params, actions=actions, cut_at_jump_m=cut)
        errors = jnp.linalg.norm(trace.image_offset, axis=-1)[:, 0]
        return errors[jump:].sum(), (errors, trace.target_yz_m[:, 0])

    program = jax.jit(jax.value_and_grad(loss, has_aux=True))  # the threshold traced: one compile for both

    def gradient_after_jump(cut):
        """(errors (T,), targets (T, 2), d(sum of the errors from the jump on) / d actions (T, 2))."""
        (_, (errors, targets)), grad = program(actions, jnp.float32(cut))
        return np.asarray(errors), np.asarray(targets), np.asarray(grad[0])

    plain, targets, plain_grad = gradient_after_jump(0.0)
    cut, _, cut_grad = gradient_after_jump(bound.CAUSAL_JUMP_M)
    moves = np.linalg.norm(np.diff(targets, axis=0), axis=-1)
    assert np.flatnonzero(moves > bound.CAUSAL_JUMP_M)[0] + 1 == jump
    np.testing.assert_array_equal(plain, cut)  # the cut changes no value
    assert np.abs(plain_grad[:jump]).max() > 0  # the non-causal bound prepares for the jump ...
    np.testing.assert_array_equal(cut_grad[:jump], 0.0)  # ... the causal one cannot
    assert np.abs(cut_grad[jump:]).max() > 0  # and still optimises after it
    causal = override(config, ["bound.causal=true"])
    assert bound.bound_hash(causal, "blinking", keys) != bound.bound_hash(config, "blinking", keys)  # stored apart
