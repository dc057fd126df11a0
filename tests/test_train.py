"""The training loop: compile-once across stages, resume == uninterrupted, vmapped seeds, CLI errors."""

from __future__ import annotations

import json
import os
import signal

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _benchmark_module import benchmark_module

from uavjax.training import checkpoint as ckpt
from uavjax import train as train_module
from uavjax.config import PD_MIX_SCHEDULES, ConfigError, override
from uavjax.training.curriculum import run_label, stages
from uavjax.env.tracking import TrackingEnv
from uavjax.training.learner import make_stage, make_train, pd_mix_probability
from uavjax.presets import preset
from uavjax.training.rundir import FORMAT_VERSION, RunDir, read_metrics

GAINS = [4.0, 0.2]


@pytest.fixture(scope="module")
def tiny():
    config = override(preset("tiny"), {"curriculum": {"training_type": "FM", "schedule": "multistage",
                                                     "staged_reward": True}})
    env = TrackingEnv(config)
    return config, env, make_train(config, env)


def test_epoch_compiles_once_across_stages_and_reward_staging(tiny):
    config, env, trainer = tiny
    traces = []

    def counted(state, stage):
        traces.append(1)
        return trainer.epoch(state, stage)

    epoch = jax.jit(counted)
    plan = stages(config)
    assert [s.dynamic_terms for s in plan] == [False, True]
    params = [make_stage(config, env, s.scenario_weights, GAINS, s.dynamic_terms) for s in plan]
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0), params[0])
    for stage in params + [make_stage(config, env, {"square": 1.0}, [1.0, 0.0], True, reward_kind="linear")]:
        state, metrics = epoch(state, stage)
    jax.block_until_ready(state)
    assert len(traces) == 1
    assert int(state.env_steps) == 3 * config.train.num_envs * config.train.vector_steps_per_epoch
    assert np.isfinite(float(metrics["image_error"]))


def test_vmapped_seeds_give_distinct_agents(tiny):
    config, env, trainer = tiny
    stage = make_stage(config, env, {"fixed": 1.0}, GAINS)
    keys = jax.random.split(jax.random.PRNGKey(3), 4)
    states = jax.jit(jax.vmap(trainer.init, in_axes=(0, None)))(keys, stage)
    states, metrics = jax.jit(jax.vmap(trainer.epoch, in_axes=(0, None)))(states, stage)
    kernels = np.asarray(jax.tree.leaves(states.td3.actor_params)[1]).reshape(4, -1)
    for i in range(4):
        for j in range(i + 1, 4):
            assert not np.allclose(kernels[i], kernels[j])
    assert metrics["image_error"].shape == (4,)


@pytest.mark.parametrize("schedule", PD_MIX_SCHEDULES)
def test_pd_mix_schedules(tiny, schedule):
    config, env, _ = tiny
    config = override(config, [f"train.pd_mix_schedule={schedule}", "train.pd_mix_start=0.8",
                               "train.pd_mix_end=0.2", "train.pd_mix_steps=100"])
    stage = make_stage(config, env, {"fixed": 1.0}, GAINS)
    values = [float(pd_mix_probability(stage, jnp.asarray(t))) for t in (0, 50, 100, 1000)]
    expected = {
        "off": [0.0, 0.0, 0.0, 0.0],
        "constant": [0.8, 0.8, 0.8, 0.8],
        "linear_decay": [0.8, 0.5, 0.2, 0.2],
        "exponential_decay": [0.8, 0.2 + 0.6 * np.exp(-0.5), 0.2 + 0.6 * np.exp(-1.0), 0.2 + 0.6 * np.exp(-10.0)],
    }[schedule]
    np.testing.assert_allclose(values, expected, atol=1e-6)


def test_curriculum_labels_and_stages():
    base = preset("tiny")
    cases = {
        ("F", "multistage", "linear", False): ("F-lin", ["stage1-fixed"]),
        ("FM", "multistage", "exponential+achievement", False): ("FM-multistage-exp+ach", ["stage1-fixed", "stage2-moving"]),
        ("FM", "one-stage", "achievement", False): ("FM-one-stage-ach", ["combinatory"]),
        ("FM", "multistage", "exponential", True): ("FM-multistage-exp-staged", ["stage1-fixed", "stage2-moving"]),
    }
    for (kind, schedule, reward, staged), (label, names) in cases.items():
        config = override(base, {"curriculum": {"training_type": kind, "schedule": schedule, "staged_reward": staged},
                                 "reward": {"kind": reward}})
        assert run_label(config) == label
        assert [s.name for s in stages(config)] == names
        assert abs(sum(s.fraction for s in stages(config)) - 1.0) < 1e-9


def _prepare_run(run_dir, config):
    """A run directory whose PD gains are already tuned (skips the search in tests)."""
    run_dir.mkdir(parents=True)
    ckpt.write_json(run_dir / "pd.json", {"tuned_gains": GAINS})
    return run_dir


def _metrics(run_dir):
    return read_metrics(run_dir)


@pytest.mark.parametrize("gradient", ["critic", pytest.param("both", marks=pytest.mark.slow)])
def test_interrupt_and_resume_matches_uninterrupted(tmp_path, monkeypatch, gradient):
    """A real SIGINT in the middle of epoch 7's bookkeeping: epoch 7 is finished and checkpointed, nothing more (the
    window learner's episodes and optimiser state too, with learner.actor_gradient=both)."""
    config = override(preset("tiny"), {"curriculum": {"training_type": "FM"},
                                       "train": {"total_env_steps": 640, "checkpoint_every_epochs": 100},
                                       "learner": {"actor_gradient": gradient, "window_steps": 4}})
    whole = _prepare_run(tmp_path / "whole", config)
    train_module.train(config, whole, progress=False, evaluate=False)

    broken = _prepare_run(tmp_path / "broken", config)
    original_write = train_module.MetricsLog.write

    def write_then_interrupt(self, record):
        if record["epoch"] == 7:  # stage 1 has 8 epochs: mid stage 1
            os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C, as the terminal sends it
        original_write(self, record)

    monkeypatch.setattr(train_module.MetricsLog, "write", write_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        train_module.train(config, broken, progress=False, evaluate=False)
    assert ckpt.latest_step(broken / "checkpoints") == 7
    assert [r["epoch"] for r in _metrics(broken)] == list(range(1, 8))
    monkeypatch.setattr(train_module.MetricsLog, "write", original_write)
    train_module.train(config, broken, resume=True, progress=False, evaluate=False)

    a, b = _metrics(whole), _metrics(broken)
    assert [r["epoch"] for r in b] == list(range(1, len(a) + 1))
    for ra, rb in zip(a, b):
        for name in ("image_error", "reward", "td3/critic_loss", "td3/actor_loss", "env_steps", "updates",
                     *(["learner/window_return"] if gradient == "both" else [])):
            assert ra[name] == pytest.approx(rb[name], rel=1e-5, abs=1e-6), (ra["epoch"], name)
    pool_a, info_a = ckpt.load_pool(whole)
    pool_b, info_b = ckpt.load_pool(broken)
    assert info_a == info_b
    for x, y in zip(jax.tree.leaves(pool_a), jax.tree.leaves(pool_b)):
        np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6)


def test_cli_refuses_existing_run_dir_and_bad_override(tmp_path, capsys):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "metrics.jsonl").write_text("{}\n")
    assert train_module.main(["--preset", "tiny", "--run-dir", str(run_dir)]) == 2
    message = capsys.readouterr().err.strip()
    assert "exists" in message and "--resume" in message and "\n" not in message
    assert train_module.main(["--preset", "tiny", "--set", "td3.lrr=1"]) == 2
    assert "unknown config key 'td3.lrr'" in capsys.readouterr().err
    assert train_module.main(["--preset", "nope"]) == 2
    assert "unknown preset" in capsys.readouterr().err
    assert train_module.main(["--resume", str(tmp_path / "missing")]) == 2
    assert "missing file" in capsys.readouterr().err


def test_corrupted_checkpoint_is_a_one_line_error(tmp_path):
    state = {"a": np.arange(6.0), "b": {"c": np.ones((2, 3), np.float32)}}
    ckpt.save_state(tmp_path / "checkpoints", 3, state)
    step, restored = ckpt.restore_state(tmp_path / "checkpoints", state)
    assert step == 3
    np.testing.assert_array_equal(restored["b"]["c"], state["b"]["c"])
    for path in (tmp_path / "checkpoints" / "3").rglob("*"):
        if path.is_file() and path.stat().st_size > 0 and "METADATA" not in path.name:
            path.write_bytes(b"\x00garbage" * 4)
    with pytest.raises(ckpt.CheckpointError) as error:
        ckpt.restore_state(tmp_path / "checkpoints", state)
    assert "cannot restore checkpoint" in str(error.value) and "\n" not in str(error.value)


def test_resume_refuses_a_run_from_another_version(tmp_path, capsys):
    run_dir = tmp_path / "old"
    ckpt.write_json(run_dir / "config.json", {"uavjax_version": "0.0.1", "format_version": FORMAT_VERSION,
                                              "config": {}})
    assert train_module.main(["--resume", str(run_dir)]) == 2
    message = capsys.readouterr().err.strip()
    assert "written by uavjax 0.0.1" in message and "\n" not in message


def test_refine_stage_adds_snapshots_that_lower_the_error(tmp_path, monkeypatch):
    """Refinement through the simulator after TD3: its chunks join the pool as one more stage, each logged, the
    poorly trained tiny actor's relative error falls below 1 (the starting actor's), and a refined snapshot chosen
    by the selection is the agent the closing table compares (selection and table stubbed: they have own tests)."""
    with pytest.raises(ConfigError, match="multiple of refine.snapshot_every") as error:
        override(preset("tiny"), ["refine.iterations=5", "refine.snapshot_every=3"])
    assert "\n" not in str(error.value)
    config = override(preset("tiny"), {
        "curriculum": {"training_type": "FM"}, "train": {"total_env_steps": 640, "checkpoint_every_epochs": 100},
        "refine": {"iterations": 8, "snapshot_every": 4, "episodes": 4, "reference_episodes": 8, "episode_seconds": 1.2,
                   "learning_rate": 3e-3, "scenario_weights": {"fixed": 1.0}}})  # the TD3 part: as the test above
    run_dir = _prepare_run(tmp_path / "run", config)
    compared = {}

    def select_last(run_dir):
        count = len(ckpt.load_pool(run_dir)[1])
        return {"chosen": count - 1, "chosen_info": {"stage_name": "refine", "epoch": 0}, "worst_ratio_to_prior": 0.9,
                "seconds": 0.0}

    monkeypatch.setattr(train_module, "selection_rule", lambda config, actor: "relative")
    monkeypatch.setattr(train_module, "select", select_last)
    monkeypatch.setattr(train_module, "compare_with_baselines", lambda env, config, agents, *a, **k: compared.update(agents) or {})
    monkeypatch.setattr(train_module, "load_or_tune_baselines", lambda *a, **k: {})
    summary = train_module.train(config, run_dir, progress=False, evaluate=True)
    assert summary["refine_s"] > 0
    pool, info = ckpt.load_pool(run_dir)
    assert list(compared) == ["RL (selected)", "RL (final)", "RL (refined)"]
    for chosen, refined, on_disk in zip(jax.tree.leaves(compared["RL (selected)"]),
                                        jax.tree.leaves(compared["RL (refined)"]), jax.tree.leaves(pool)):
        np.testing.assert_array_equal(chosen, refined)
        np.testing.assert_array_equal(chosen, on_disk[-1])
    refined = [row for row in info if row["stage_name"] == "refine"]
    assert [row["refine_steps"] for row in refined] == [4, 8]
    assert [row["start"] for row in refined] == ["trained", "trained"]  # the tiny preset's actor has no prior
    # each step flies 4 episodes of their first 1.2 s (30 steps at 25 Hz) of the tiny preset's 2 s
    assert refined[1]["env_steps"] - refined[0]["env_steps"] == 4 * 4 * 30
    assert {row["stage"] for row in refined} == {len(stages(config)) + 1}
    log = [json.loads(line) for line in (run_dir / "refine.jsonl").read_text().splitlines()]
    assert [row["refine_steps"] for row in log] == [4, 8]
    assert all(np.isfinite(row["loss"]) for row in log)
    assert log[-1]["loss"] < 1.0, log  # relative to the starting actor's error on the same scenario
    # benchmarks/refine_sweep.py's starts on this run: --start td3 is TD3's last snapshot, --start last the refined one
    sweep = benchmark_module("refine_sweep")
    run = RunDir(run_dir)
    td3_index = max(i for i, row in enumerate(info) if row["stage_name"] != "refine")
    for start, index in (("td3", td3_index), ("last", len(info) - 1)):
        for got, stored in zip(jax.tree.leaves(sweep.start_actor(run, start)), jax.tree.leaves(pool)):
            np.testing.assert_array_equal(got, stored[index])
    with pytest.raises(ConfigError, match="--start"):
        sweep.start_actor(run, "first")


def test_planned_pool_stages_match_the_snapshots_the_loop_takes():
    from uavjax.training.loop import planned_pool_stages

    # every 5 epochs and at each stage's end: 12 epochs -> 5, 10, 12; 5 epochs -> 5
    assert planned_pool_stages([12, 5], 5) == [1, 1, 1, 2]
    assert planned_pool_stages([125], 5) == [1] * 25
