"""`python -m uavjax.train`: TD3 with PD-guided exploration over the fixed -> moving curriculum.

    python -m uavjax.train                          # embedded default (preset cpu), minutes on a laptop
    python -m uavjax.train --preset gpu --set train.total_env_steps=5e6
    python -m uavjax.train --config experiments/configs/fm_multistage_expach.toml
    python -m uavjax.train --resume runs/F-exp+ach-20261213-031500

One host sync per epoch: the compiled epoch (learner.make_train) runs steps_per_epoch vector env
steps and the epoch's gradient updates on the device; the host then logs one line of metrics,
snapshots the actor into the agent pool every snapshot_every_epochs and writes a full checkpoint
every checkpoint_every_epochs (and on Ctrl-C). Run-directory layout: uavjax/training/checkpoint.py.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import pathlib
import shutil
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from uavjax.training.compile_cache import enable_compilation_cache
from uavjax.training import checkpoint as ckpt
from uavjax.training import sharding
from uavjax.config import Config, ConfigError, load_file, override, to_dict
from uavjax.training.curriculum import Stage, run_label, stages
from uavjax.env.tracking import TrackingEnv
from uavjax.training.learner import TrainState, make_stage, make_train
from uavjax.evaluation.baselines import baseline_rows, load_or_tune_baselines
from uavjax.evaluation.compare import compare, summarise
from uavjax.evaluation.pd_tuning import tune_pd
from uavjax.reporting import markdown
from uavjax.presets import PRESETS, preset
from uavjax.training.prior import prior_matrix, tune_prior
from uavjax.training.xla_flags import apply_xla_flags

DEFAULT_PRESET = "cpu"


class TrainingError(RuntimeError):
    """Training cannot go on (non-finite loss or parameters); the last good checkpoint is kept."""


def epochs_per_stage(config: Config, plan: list[Stage]) -> list[int]:
    """Epoch count of each stage from the env-step budget."""
    per_epoch = config.train.num_envs * config.train.steps_per_epoch
    return [max(1, math.ceil(stage.fraction * config.train.total_env_steps / per_epoch)) for stage in plan]


def tuned_pd_gains(env: TrackingEnv, config: Config, run_dir: pathlib.Path | None) -> np.ndarray:
    """The PD gains tuned on this plant (cached in run_dir/pd.json)."""
    path = None if run_dir is None else run_dir / "pd.json"
    if path is not None and path.is_file():
        return np.asarray(ckpt.read_json(path)["tuned_gains"], np.float32)
    gains, search = tune_pd(env, config)
    if path is not None:
        ckpt.write_json(path, {"tuned_gains": gains.tolist(), "search": search})
    return gains


def tuned_prior_gains(env: TrackingEnv, config: Config, run_dir: pathlib.Path | None) -> np.ndarray | None:
    """The PD+FF prior gains (kp, kd, kff) tuned on this plant (cached in run_dir/prior.json); None without a prior."""
    if config.train.actor_prior == "none":
        return None
    path = None if run_dir is None else run_dir / "prior.json"
    if path is not None and path.is_file():
        return np.asarray(ckpt.read_json(path)["gains"], np.float32)
    gains, search = tune_prior(env, config)
    if path is not None:
        ckpt.write_json(path, {"kind": config.train.actor_prior, "gains": gains.tolist(), "search": search})
    return gains


CLOSING_SCENARIOS = ("fixed", "square", "blinking", "circle", "random")


def compare_with_baselines(env: TrackingEnv, config: Config, actor_params, pd_gains, run_dir: pathlib.Path | None,
                           scenarios=CLOSING_SCENARIOS, log=print) -> dict:
    """The final agent against every classical baseline and the bound on the test episodes (compare.summarise).

    The tuned baselines are cached in run_dir/baselines.json (evaluate reuses them).
    """
    path = None if run_dir is None else pathlib.Path(run_dir) / "baselines.json"
    tuned = load_or_tune_baselines(env, config, path, scenarios, log)
    comparison = compare(env, config, scenarios, {"RL": actor_params},
                         lambda scenario: baseline_rows(tuned, scenario, (config.pd.kp, config.pd.kd), pd_gains))
    return summarise(comparison, config, env.dt)


def print_comparison(summary: dict) -> None:
    """The closing table: mean and steady-phase error per scenario of the agent, every baseline and the bound."""
    for metric in ("mean_error", "steady_error"):
        print(f"{metric.replace('_', ' ')} per scenario:")
        print("\n".join(markdown.comparison_table(summary, metric)))
    print(markdown.COMPARISON_NOTE)


class MetricsLog:
    """metrics.jsonl (one line an epoch), and TensorBoard scalars when tensorboardX is installed."""

    def __init__(self, run_dir: pathlib.Path):
        self.path = run_dir / "metrics.jsonl"
        self.writer = None
        try:
            from tensorboardX import SummaryWriter  # optional

            self.writer = SummaryWriter(str(run_dir / "tensorboard"))
        except ImportError:
            pass

    def write(self, record: dict) -> None:
        with self.path.open("a") as handle:
            handle.write(json.dumps(record) + "\n")
        if self.writer is not None:
            for name, value in record.items():
                if isinstance(value, (int, float)):
                    self.writer.add_scalar(name, value, record["env_steps"])

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def check_finite(metrics: dict, epoch: int, checkpoint_dir: pathlib.Path) -> None:
    """Raises TrainingError if a loss or parameter norm of the epoch is NaN/inf (nothing of it is saved)."""
    bad = [name for name, value in metrics.items() if name.startswith("td3/") and not np.isfinite(value)]
    if bad:
        last = ckpt.latest_step(checkpoint_dir)
        kept = f"last good checkpoint {checkpoint_dir}/{last} kept" if last is not None else "no checkpoint written yet"
        raise TrainingError(f"non-finite {', '.join(bad)} at epoch {epoch}; training stopped, {kept}")


def train(config: Config, run_dir: pathlib.Path, resume: bool = False, progress: bool = True,
          evaluate: bool = True) -> dict:
    """Trains one seed into run_dir (resuming from its newest checkpoint if asked); returns the summary.

    evaluate=False skips the final comparison against the baselines (summary without final_comparison).
    """
    run_dir = pathlib.Path(run_dir)
    apply_xla_flags(config)  # before anything starts JAX's backend
    mesh = sharding.mesh_for(config)  # sizes checked against the device count before anything compiles
    env = TrackingEnv(config)
    plan = stages(config)
    epochs = epochs_per_stage(config, plan)
    if not resume:
        ckpt.write_json(run_dir / "config.json", {**ckpt.run_header(), "label": run_label(config),
                                                  "config": to_dict(config)})
    pd_gains = tuned_pd_gains(env, config, run_dir)
    prior_gains = tuned_prior_gains(env, config, run_dir)
    actor_prior = None if prior_gains is None else prior_matrix(prior_gains)
    stage_params = [make_stage(config, env, s.scenario_weights, pd_gains, s.dynamic_terms) for s in plan]
    key = jax.random.PRNGKey(config.train.seed)
    compiled = sharding.jit_trainer(make_train(config, env, mesh, actor_prior), mesh, key, stage_params[0])
    epoch_fn, restart = compiled.epoch, compiled.restart

    state = compiled.init(key, stage_params[0])
    position = {"stage": 0, "epoch_in_stage": 0, "epoch": 0, "wall_s": 0.0}
    pool: list = []
    pool_info: list[dict] = []
    checkpoint_dir = run_dir / "checkpoints"
    if resume:
        step, saved = ckpt.restore_state(checkpoint_dir, {"train": _checkpointable(state, config),
                                                           "position": _position_tree(position)})
        state = sharding.place(_merge_restored(state, saved["train"], config), compiled.shardings)
        position = {k: (float(v) if k == "wall_s" else int(v)) for k, v in saved["position"].items()}
        pool, pool_info = _load_stage_pool(run_dir, position["stage"])
        print(f"resumed {run_dir} at epoch {position['epoch']} (stage {position['stage'] + 1}, "
              f"{int(state.env_steps)} env steps)")

    log = MetricsLog(run_dir)
    total_epochs = sum(epochs)
    bar = _progress_bar(total_epochs, position["epoch"], progress)
    start_wall = time.time() - position["wall_s"]
    compile_s = None

    def save_checkpoint(current: TrainState) -> None:
        position["wall_s"] = time.time() - start_wall
        ckpt.save_state(checkpoint_dir, position["epoch"], {"train": _checkpointable(current, config),
                                                             "position": _position_tree(position)})
        ckpt.save_pool(run_dir, position["stage"] + 1, pool, pool_info)

    pending = None
    try:
        for stage_index in range(position["stage"], len(plan)):
            stage, params = plan[stage_index], stage_params[stage_index]
            if stage_index > position["stage"] or (position["epoch_in_stage"] == 0 and stage_index > 0):
                position.update(stage=stage_index, epoch_in_stage=0)
                pool, pool_info = [], []
                state = restart(state, params, not config.curriculum.keep_buffer)
            while position["epoch_in_stage"] < epochs[stage_index]:
                tick = time.time()
                pending, metrics = epoch_fn(state, params)
                metrics = {k: float(v) for k, v in jax.device_get(metrics).items()}  # the epoch's one host sync
                state, pending = pending, None
                elapsed = time.time() - tick
                compile_s = elapsed if compile_s is None else compile_s
                position["epoch"] += 1
                position["epoch_in_stage"] += 1
                check_finite(metrics, position["epoch"], checkpoint_dir)
                record = {"epoch": position["epoch"], "stage": stage.name, "wall_s": time.time() - start_wall,
                          "env_steps_per_s": config.train.num_envs * config.train.steps_per_epoch / elapsed,
                          **metrics}
                log.write(record)
                bar.set_postfix_str(f"{stage.name} {record['env_steps_per_s']:.3g} steps/s "
                                    f"err {metrics['image_error']:.3f}", refresh=False)
                bar.update(1)
                if position["epoch_in_stage"] % config.train.snapshot_every_epochs == 0 or \
                        position["epoch_in_stage"] == epochs[stage_index]:
                    pool.append(jax.device_get(state.td3.actor_params))
                    pool_info.append({"stage": stage_index + 1, "stage_name": stage.name,
                                      "epoch": position["epoch"], "env_steps": int(metrics["env_steps"])})
                if position["epoch"] % config.train.checkpoint_every_epochs == 0:
                    save_checkpoint(state)
            ckpt.save_pool(run_dir, stage_index + 1, pool, pool_info)
    except KeyboardInterrupt:
        current = pending if pending is not None else state
        jax.block_until_ready(current)
        save_checkpoint(current)
        bar.close()
        log.close()
        print(f"\ninterrupted: checkpoint saved at epoch {position['epoch']}; continue with "
              f"python -m uavjax.train --resume {run_dir}")
        raise
    finally:
        bar.close()
        log.close()
    save_checkpoint(state)
    wall = time.time() - start_wall
    summary = {"label": run_label(config), "wall_s": wall, "first_epoch_s_incl_compile": compile_s,
               "env_steps": int(state.env_steps), "updates": int(state.updates), "pd_gains": list(map(float, pd_gains))}
    if evaluate:
        tick = time.time()
        comparison = compare_with_baselines(env, config, jax.device_get(state.td3.actor_params), pd_gains, run_dir,
                                            log=print if progress else None)
        summary["final_comparison"] = comparison
        summary["final_agent_vs_pd"] = {scenario: entry["controllers"] for scenario, entry in comparison.items()}
        summary["final_comparison_s"] = time.time() - tick
    ckpt.write_json(run_dir / "summary.json", summary)
    return summary


def _checkpointable(state: TrainState, config: Config):
    """The TrainState pytree to save (the replay buffer only if train.checkpoint_buffer)."""
    return state if config.train.checkpoint_buffer else state.replace(buffer=None)


def _merge_restored(state: TrainState, restored, config: Config) -> TrainState:
    restored = jax.tree.map(jnp.asarray, restored)
    if config.train.checkpoint_buffer:
        return restored
    return restored.replace(buffer=state.buffer)


def _position_tree(position: dict) -> dict:
    return {k: np.asarray(v, np.float64 if k == "wall_s" else np.int64) for k, v in position.items()}


def _load_stage_pool(run_dir: pathlib.Path, stage_index: int) -> tuple[list, list]:
    directory = run_dir / "pool" / f"stage{stage_index + 1}"
    if ckpt.latest_step(directory) is None:
        return [], []
    stacked, info = ckpt.load_pool_stage(directory)
    count = len(info)
    return [jax.tree.map(lambda x: x[i], stacked) for i in range(count)], info


def _progress_bar(total: int, initial: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, disable=not enabled, unit="epoch", dynamic_ncols=True,
                mininterval=1.0)


def build_config(args) -> Config:
    """Preset, then config file, then --set overrides (the one override mechanism).

    A config file may name its base preset (top-level `preset = "method"`); --preset takes precedence.
    """
    values = load_file(args.config) if args.config else {}
    named = values.pop("preset", None)
    config = preset(args.preset or named or DEFAULT_PRESET)
    return override(override(config, values), args.set)


def main(argv=None) -> int:
    """CLI entry point."""
    enable_compilation_cache()
    parser = argparse.ArgumentParser(prog="python -m uavjax.train", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", help=f"one of {', '.join(PRESETS)} (default: the config file's preset, else "
                                          f"{DEFAULT_PRESET})")
    parser.add_argument("--config", help="TOML or JSON file of overrides (and its `preset`), applied after the preset")
    parser.add_argument("--set", nargs="*", default=[], metavar="SECTION.FIELD=VALUE", help="overrides, applied last")
    parser.add_argument("--run-dir", help="run directory (default runs/<label>-<time>)")
    parser.add_argument("--resume", metavar="RUN_DIR", help="continue a run from its newest checkpoint")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing run directory")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    try:
        if args.resume:
            run_dir = pathlib.Path(args.resume)
            config = ckpt.load_run_config(run_dir)
            if args.set or args.config:
                raise ConfigError("--resume continues the saved config; drop --set / --config")
            if ckpt.latest_step(run_dir / "checkpoints") is None:
                raise ConfigError(f"run {run_dir} has no checkpoint to resume from")
        else:
            config = build_config(args)
            stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
            run_dir = pathlib.Path(args.run_dir or f"runs/{run_label(config)}-{stamp}")
            if run_dir.exists() and any(run_dir.iterdir()):
                if not args.overwrite:
                    raise ConfigError(f"run directory {run_dir} exists; use --resume {run_dir} or --overwrite")
                shutil.rmtree(run_dir)
            run_dir.mkdir(parents=True, exist_ok=True)
        apply_xla_flags(config)  # before the first use of JAX's backend (the line below)
        print(f"run {run_dir}  label {run_label(config)}  backend {jax.default_backend()}  "
              f"{config.train.num_envs} envs  {config.train.total_env_steps:.3g} env steps  "
              f"{sharding.device_count(config.train.devices)} device(s)")
        summary = train(config, run_dir, resume=bool(args.resume), progress=not args.no_progress)
    except (ConfigError, ckpt.CheckpointError, TrainingError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    print(f"trained {summary['env_steps']} env steps, {summary['updates']} updates in {summary['wall_s']:.0f} s "
          f"(first epoch incl. compile {summary['first_epoch_s_incl_compile']:.1f} s)")
    print(f"final agent vs the classical baselines ({config.eval.episodes} test episodes per scenario, "
          f"{summary['final_comparison_s']:.0f} s incl. baseline tuning; PD tuned = the run's kp={summary['pd_gains'][0]:.2f} "
          f"kd={summary['pd_gains'][1]:.2f}):")
    print_comparison(summary["final_comparison"])
    print(f"run directory: {run_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
