"""`python -m uavjax.train`: TD3 with PD-guided exploration over the fixed -> moving curriculum.

    python -m uavjax.train                          # embedded default (preset cpu), minutes on a laptop
    python -m uavjax.train --preset gpu --set train.total_env_steps=5e6
    python -m uavjax.train --config experiments/configs/fm_multistage_expach.toml
    python -m uavjax.train --resume runs/F-exp+ach-20261213-031500

The host loop is uavjax/training/loop.py (one host sync per epoch; snapshots into the agent pool
every snapshot_every_epochs; a checkpoint with the pool every checkpoint_every_epochs and at the
epoch boundary after Ctrl-C); this module adds the metrics log, the progress bar, the PD tuning,
the final comparison and the CLI. The run directory is locked while a trainer uses it. Layout and
reader: uavjax/training/rundir.py.
"""

from __future__ import annotations

import datetime
import json
import pathlib
import shutil
import sys
import time
import weakref

import jax
import numpy as np

from uavjax import cli
from uavjax.config import Config, ConfigError, to_dict
from uavjax.env.tracking import TrackingEnv, make_env
from uavjax.evaluation.pd_tuning import tune_pd
from uavjax.memory import check_memory, train_parts
from uavjax.presets import DEFAULT_PRESET, PRESETS
from uavjax.presets import build_config as build_config_from
from uavjax.training import checkpoint as ckpt
from uavjax.training import sharding
from uavjax.training.compile_cache import enable_compilation_cache
from uavjax.training.curriculum import run_label, stages
from uavjax.training.learner import make_stage, make_train
from uavjax.training.loop import (EpochRecord, LoopFns, Position, RunCheckpointer, Snapshot,  # noqa: F401
                                  TrainingError, check_finite, epochs_per_stage, planned_pool_stages, run_loop)
from uavjax.training.prior import prior_matrix, tune_prior
from uavjax.training.background import Background
from uavjax.training.refine import compile_refinement, refine, refined_env_steps
from uavjax.training.rundir import (RunDir, RunLock, clear_run_dir, is_empty_run_dir, read_pd_gains,
                                    write_run_config)
from uavjax.evaluation.baselines import baseline_rows, load_or_tune_baselines
from uavjax.evaluation.compare import compare, compile_comparison, summarise
from uavjax.evaluation.selection import RELATIVE_SCENARIOS, compile_relative_selection, select, selection_rule
from uavjax.reporting import markdown
from uavjax.training.xla_flags import apply_xla_flags



_TRAINERS: "weakref.WeakKeyDictionary[TrackingEnv, dict]" = weakref.WeakKeyDictionary()


def shared_trainer(config: Config, env: TrackingEnv, mesh, actor_prior, key, stage) -> sharding.ShardedTrainer:
    """The jitted trainer for an env (make_env's), the td3, learner and train sections (but the seed), mesh and prior.

    Built once: a later train in the process with the same static settings (a resume, another seed)
    reuses the traced and compiled epoch instead of tracing it again."""
    values = to_dict(config)
    sections = {"td3": values["td3"], "learner": values["learner"], "train": {**values["train"], "seed": None}}
    prior = None if actor_prior is None else np.asarray(actor_prior, np.float32).tobytes()
    cache_key = (json.dumps(sections, sort_keys=True), mesh, prior)
    per_env = _TRAINERS.setdefault(env, {})
    if cache_key not in per_env:
        per_env[cache_key] = sharding.jit_trainer(make_train(config, env, mesh, actor_prior), mesh, key, stage)
    return per_env[cache_key]


def tuned_pd_gains(env: TrackingEnv, config: Config, run_dir: pathlib.Path | None) -> np.ndarray:
    """The PD gains tuned on this plant (cached in run_dir/pd.json)."""
    path = None if run_dir is None else run_dir / "pd.json"
    if path is not None and path.is_file():
        return read_pd_gains(run_dir)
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


CLOSING_SCENARIOS = RELATIVE_SCENARIOS  # the closing table's scenarios are those the relative selection judges on


def compare_with_baselines(env: TrackingEnv, config: Config, agents, pd_gains, run_dir: pathlib.Path | None,
                           scenarios=CLOSING_SCENARIOS, log=print) -> dict:
    """Agents against every classical baseline and the bound on the test episodes (compare.summarise).

    agents: {name: actor params}, or one actor's params (named "RL"). The tuned baselines are cached in
    run_dir/baselines.json (evaluate reuses them).
    """
    if "params" in agents:  # one actor's flax variables
        agents = {"RL": agents}
    path = None if run_dir is None else pathlib.Path(run_dir) / "baselines.json"
    tuned = load_or_tune_baselines(env, config, path, scenarios, log)
    comparison = compare(env, config, scenarios, agents,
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


def train(config: Config, run_dir: pathlib.Path, resume: bool = False, progress: bool = True,
          evaluate: bool = True) -> dict:
    """Trains one seed into run_dir (resuming from its newest checkpoint if asked); returns the summary.

    evaluate=False skips the final comparison against the baselines (summary without final_comparison).
    Holds the run directory's lock throughout; a resume of a finished run is refused.
    """
    run_dir = pathlib.Path(run_dir)
    if resume and (run_dir / "summary.json").is_file():  # before the lock: a refused resume touches nothing
        raise ckpt.CheckpointError(f"run {run_dir} finished already (summary.json); nothing to resume")
    with RunLock(run_dir):
        return _train_locked(config, run_dir, resume, progress, evaluate)


def _train_locked(config: Config, run_dir: pathlib.Path, resume: bool, progress: bool, evaluate: bool) -> dict:
    apply_xla_flags(config)  # before anything starts JAX's backend
    mesh = sharding.mesh_for(config)  # sizes checked against the device count before anything compiles
    if config.refine.iterations:
        sharding.refine_mesh(config)  # likewise the refinement's, before TD3 spends minutes
    env = make_env(config)
    plan = stages(config)
    epochs = epochs_per_stage(config, plan)
    if not resume:
        write_run_config(run_dir, config, run_label(config))
    tick = time.time()
    tuned = None
    try:
        if evaluate and not resume and config.train.actor_prior != "none":
            # the baselines first: the run's PD and prior are then searched on points their grid flew already (a
            # plain run's PD alone gains little from it; a resume has its pd.json and prior.json, and writes nothing
            # before its checkpoint loads)
            tuned = load_or_tune_baselines(env, config, run_dir / "baselines.json", CLOSING_SCENARIOS)
        pd_gains = tuned_pd_gains(env, config, run_dir)
        prior_gains = tuned_prior_gains(env, config, run_dir)
    except KeyboardInterrupt:  # nothing of the tuning is saved but what finished (pd.json, prior.json)
        raise KeyboardInterrupt(f"during the tuning of the baselines, PD and prior gains; continue with "
                                f"python -m uavjax.train --resume {run_dir}") from None
    tuning_s = time.time() - tick
    actor_prior = None if prior_gains is None else prior_matrix(prior_gains)
    stage_params = [make_stage(config, env, s.scenario_weights, pd_gains, s.dynamic_terms) for s in plan]
    key = jax.random.PRNGKey(config.train.seed)
    compiled = shared_trainer(config, env, mesh, actor_prior, key, stage_params[0])
    actor_shape = compiled.state_shape.td3.averaged_actor_params
    refinement = None
    if config.refine.iterations:  # its programs compile on the idle core while TD3 compiles and trains
        refinement = Background(lambda: compile_refinement(env, config, actor_shape), "uavjax-refine-compile")
    closing = None
    if evaluate and not config.refine.iterations:  # without a refinement they compile while TD3 trains
        planned = planned_pool_stages(epochs, config.train.snapshot_every_epochs)
        closing = Background(lambda: compile_closing(env, config, actor_shape, planned, tuned, pd_gains),
                             "uavjax-closing-compile")
    state = compiled.init(key, stage_params[0])
    checkpointer = RunCheckpointer(run_dir, config)
    position, pool = Position(), []
    if resume:
        state, position, pool = checkpointer.restore(state)
        state = sharding.place(state, compiled.shardings)
        print(f"resumed {run_dir} at epoch {position.epoch} (stage {position.stage + 1}, "
              f"{int(state.env_steps)} env steps)")

    log = MetricsLog(run_dir)
    bar = _progress_bar(sum(epochs), position.epoch, progress)
    first_epoch_s = []
    transitions_per_epoch = config.train.num_envs * config.train.vector_steps_per_epoch

    def on_epoch(record: EpochRecord) -> None:
        metrics = {k: float(v) for k, v in record.metrics.items()}
        check_finite(metrics, record.position.epoch, checkpointer.directory)
        first_epoch_s.append(record.elapsed_s)
        line = {"epoch": record.position.epoch, "stage": record.stage.name, "wall_s": record.position.wall_s,
                "env_steps_per_s": transitions_per_epoch / record.elapsed_s, **metrics}
        log.write(line)
        bar.set_postfix_str(f"{record.stage.name} {line['env_steps_per_s']:.3g} steps/s "
                            f"err {metrics['image_error']:.3f}", refresh=False)
        bar.update(1)

    clear_buffer = not config.curriculum.keep_buffer
    fns = LoopFns(compiled.epoch, lambda s, p: compiled.restart(s, p, clear_buffer))
    try:
        result = run_loop(fns, plan, stage_params, epochs, state, snapshot_every=config.train.snapshot_every_epochs,
                          position=position, pool=pool, on_epoch=on_epoch, checkpointer=checkpointer)
    except KeyboardInterrupt:
        bar.close()
        newest = ckpt.latest_step(checkpointer.directory)
        raise KeyboardInterrupt(f"newest checkpoint at epoch {newest if newest is not None else 0}; continue with "
                                f"python -m uavjax.train --resume {run_dir}") from None
    finally:
        bar.close()
        log.close()
    state = result.state
    summary = {"label": run_label(config), "tuning_s": tuning_s, "wall_s": result.position.wall_s,
               "first_epoch_s_incl_compile": first_epoch_s[0] if first_epoch_s else None,
               "env_steps": int(state.env_steps), "updates": int(state.updates), "pd_gains": list(map(float, pd_gains))}
    refined = []
    if evaluate and config.refine.iterations:  # the selection's and the closing table's programs compile meanwhile
        stages_of_pool = [s.info["stage"] for s in result.pool] + [len(plan) + 1] * (
            config.refine.iterations // config.refine.snapshot_every)
        closing = Background(lambda: compile_closing(env, config, actor_shape, stages_of_pool, tuned, pd_gains),
                             "uavjax-closing-compile")
    if config.refine.iterations:
        try:
            refined, summary["refine_s"] = refine_stage(config, env, state, run_dir, len(plan) + 1,
                                                        result.position.epoch, progress, refinement.result)
        except KeyboardInterrupt:
            raise KeyboardInterrupt(f"during the refinement: TD3 is saved (epoch {result.position.epoch}); "
                                    f"python -m uavjax.train --resume {run_dir} refines again from there") from None
    pool = result.pool + refined
    if refined:
        checkpointer.publish(pool)
    if evaluate:
        tick = time.time()
        if closing is not None:
            try:
                closing.result()
            except Exception as error:  # only a head start: the programs compile when used
                print(f"warning: the selection's and closing table's programs did not compile ahead ({error}); "
                      f"they compile now", file=sys.stderr)
        agents = {"RL (final)": jax.device_get(state.td3.averaged_actor_params)}
        if refined:
            agents["RL (refined)"] = refined[-1].actor_params
        if pool and selection_rule(config, pool[0].actor_params) == "relative":
            chosen = select(run_dir)  # the run's pool on disk; writes selection.json and selection.png
            summary["selected_agent"] = {"index": chosen["chosen"], **chosen["chosen_info"],
                                         "worst_ratio_to_prior": chosen["worst_ratio_to_prior"],
                                         "selection_s": chosen["seconds"]}
            agents = {"RL (selected)": pool[chosen["chosen"]].actor_params, **agents}
        comparison = compare_with_baselines(env, config, agents, pd_gains, run_dir, log=print if progress else None)
        summary["final_comparison"] = comparison
        summary["final_agent_vs_pd"] = {scenario: entry["controllers"] for scenario, entry in comparison.items()}
        summary["final_comparison_s"] = time.time() - tick
    ckpt.write_json(run_dir / "summary.json", summary)
    return summary


def compile_closing(env: TrackingEnv, config: Config, actor_shape, stages_of_pool: list[int], tuned: dict | None,
                    pd_gains) -> None:
    """Compiles, into the persistent cache, the programs train's end runs after a refinement: the relative
    selection's (for a pool of these stages) and the closing table's (the selected, final and refined agents
    against the classical rows of the tuned baselines; skipped where they are not known yet)."""
    relative = selection_rule(config, actor_shape) == "relative"
    if relative:
        compile_relative_selection(env, config, actor_shape, stages_of_pool)
    if tuned is not None:
        scenario = CLOSING_SCENARIOS[0]
        rows = baseline_rows(tuned, scenario, (config.pd.kp, config.pd.kd), pd_gains)
        compile_comparison(env, config, scenario, actor_shape, 2 + relative, len(rows))


def refine_stage(config: Config, env: TrackingEnv, state, run_dir: pathlib.Path, stage: int, epoch: int,
                 progress: bool, programs=None) -> tuple[list[Snapshot], float]:
    """Refines TD3's final (averaged) actor, or its bare prior (refine.start), through the simulator
    (uavjax/training/refine.py); returns its
    snapshots as pool stage `stage` ("refine") and the seconds it took. Each chunk is logged to refine.jsonl.
    programs: refine's compiled programs, or a function returning them (train's background compile).

    Not checkpointed inside: a resume after a crash here restarts the refinement from the saved end of TD3
    (the same keys, so the same result); TD3's work is never lost."""
    tick = time.time()
    shutil.rmtree(run_dir / "pool" / f"stage{stage}", ignore_errors=True)  # a crashed attempt's snapshots
    log_path = run_dir / "refine.jsonl"
    log_path.write_text("")
    bar = _progress_bar(config.refine.iterations, 0, progress, unit="step")
    bar.set_description_str("refine")

    def on_chunk(done: int, losses: np.ndarray, seconds: float, actor_params) -> None:
        with log_path.open("a") as handle:
            handle.write(json.dumps({"refine_steps": done, "loss": float(losses.mean()), "loss_last": float(losses[-1]),
                                     "seconds": seconds}) + "\n")
        bar.set_postfix_str(f"relative error {losses.mean():.3f}", refresh=False)
        bar.update(len(losses))

    try:
        snapshots = refine(env, config, jax.device_get(state.td3.averaged_actor_params),
                           jax.random.PRNGKey(config.train.seed), on_chunk, programs, log=bar.write)
    finally:
        bar.close()
    base = {"stage": stage, "stage_name": "refine", "epoch": epoch}
    pool = [Snapshot(actor, {**base, "env_steps": int(state.env_steps) + refined_env_steps(config, env, info["refine_steps"]),
                             **info}) for actor, info in snapshots]
    return pool, time.time() - tick


def _progress_bar(total: int, initial: int, enabled: bool, unit: str = "epoch"):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, disable=not enabled, unit=unit, dynamic_ncols=True, mininterval=1.0)


def build_config(args) -> Config:
    """Preset, then config file, then --set overrides (the one override mechanism).

    A config file may name its base preset (top-level `preset = "method"`); --preset takes precedence.
    """
    devices = [] if getattr(args, "devices", None) is None else [f"train.devices={args.devices}"]
    return build_config_from(args.preset, args.config, [*args.set, *devices])


def main(argv=None) -> int:
    """CLI entry point."""
    if not jax.config.jax_compilation_cache_dir:  # keep a cache the caller (e.g. the tests) already chose
        enable_compilation_cache()
    parser = cli.Parser("python -m uavjax.train", __doc__)
    parser.add_argument("--preset", help=f"one of {', '.join(PRESETS)} (default: the config file's preset, else "
                                          f"{DEFAULT_PRESET})")
    parser.add_argument("--config", help="TOML or JSON file of overrides (and its `preset`), applied after the preset")
    parser.add_argument("--set", nargs="*", default=[], metavar="SECTION.FIELD=VALUE", help="overrides, applied last")
    parser.add_argument("--run-dir", help="run directory (default runs/<label>-<time>)")
    parser.add_argument("--devices", type=int, help="devices to split the envs over (0 = all): --set train.devices=N")
    parser.add_argument("--resume", metavar="RUN_DIR", help="continue a run from its newest checkpoint")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing run directory")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return cli.run(parser, _train_cli, argv, errors=cli.BAD_INPUT + (TrainingError,))


def _train_cli(args) -> int:
    """The CLI's work on parsed arguments (Ctrl-C: exit code 130, cli.run)."""
    if args.resume:
        run_dir = pathlib.Path(args.resume)
        if args.set or args.config or args.devices is not None:
            raise ConfigError("--resume continues the saved config; drop --set / --config / --devices")
        run = RunDir(run_dir)
        run.check_same_version()
        config = run.config
        if run.finished:
            print(f"run {run_dir} finished already (summary.json); nothing to resume, nothing changed")
            return 0
    else:
        config = build_config(args)
        stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
        run_dir = pathlib.Path(args.run_dir or f"runs/{run_label(config)}-{stamp}")
        if run_dir.exists() and not run_dir.is_dir():
            raise ConfigError(f"--run-dir {run_dir} is a file, not a directory")
        cli.writable_folder(run_dir, "--run-dir")
        if not is_empty_run_dir(run_dir) and not args.overwrite:
            raise ConfigError(f"run directory {run_dir} exists; use --resume {run_dir} or --overwrite")
    apply_xla_flags(config)  # before the first use of JAX's backend (the memory check's device, the print below)
    check_memory(train_parts(config), f"the run {run_dir}")  # before anything is written or allocated
    with RunLock(run_dir):  # refused here (one line, the holder's pid) while another trainer uses it
        if args.overwrite and not args.resume:
            clear_run_dir(run_dir)
        print(f"run {run_dir}  label {run_label(config)}  backend {jax.default_backend()}  "
              f"{config.train.num_envs} envs  {config.train.total_env_steps:.3g} env steps  "
              f"{sharding.device_count(config.train.devices)} device(s)"
              + (f", the refinement's episodes over {sharding.device_count(config.refine.devices)}"
                 if config.refine.iterations else ""))
        summary = train(config, run_dir, resume=bool(args.resume), progress=not args.no_progress)
    first_epoch_s = summary["first_epoch_s_incl_compile"]  # None: a resume with no TD3 epoch left to run
    print(f"tuned the classical baselines, the PD and the prior in {summary['tuning_s']:.0f} s; "
          f"trained {summary['env_steps']} env steps, {summary['updates']} updates in {summary['wall_s']:.0f} s"
          + (f" (first epoch incl. compile {first_epoch_s:.1f} s)" if first_epoch_s is not None else "")
          + (f", then refined in {summary['refine_s']:.0f} s" if "refine_s" in summary else ""))
    selected = summary.get("selected_agent")
    if selected:
        print(f"selected agent: snapshot {selected['index']} ({selected['stage_name']}, epoch {selected['epoch']}), "
              f"worst validation ratio to the strongest classical (the prior, scaled) {selected['worst_ratio_to_prior']:.3f} "
              f"({'beats' if selected['worst_ratio_to_prior'] < 1 else 'does not beat'} it; "
              f"selection {selected['selection_s']:.0f} s)")
    print(f"agents vs the classical baselines ({config.eval.episodes} test episodes per scenario, "
          f"{summary['final_comparison_s']:.0f} s incl. the selection; PD tuned = the run's "
          f"kp={summary['pd_gains'][0]:.2f} kd={summary['pd_gains'][1]:.2f}):")
    print_comparison(summary["final_comparison"])
    print(f"run directory: {run_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
