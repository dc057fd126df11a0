"""The PD baseline: the PD tracker as a policy, and a vmapped grid search that tunes its gains.

Every comparison in uavjax is made against both the default gains (config pd.kp, pd.kd) and the
gains tuned here on the same plant and scenarios. `python -m uavjax.pd_baseline` prints both;
`python -m uavjax.pd_baseline --ship` tunes (or loads) every classical baseline of the config and writes
them to the package's store (uavjax/stores/baselines), which a fresh install reads instead of tuning.
"""

from __future__ import annotations

import json
import sys
import time
import weakref

import jax
import jax.numpy as jnp
import numpy as np

from uavjax import cli
from uavjax.training.compile_cache import enable_compilation_cache
from uavjax.config import Config, override
from uavjax.control.pd import pd_action
from uavjax.env.observation import obs_field
from uavjax.env.tracking import TrackingEnv, make_env
from uavjax.evaluation.baselines import (SHIPPED_STORE, classical_policy, load_or_tune_baselines, search_record,
                                         tune_gains)
from uavjax.evaluation.episode_keys import scenario_keys
from uavjax.evaluation.rollout import make_evaluator
from uavjax.presets import DEFAULT_PRESET, PRESETS, build_config

TUNING_SCENARIOS = ("fixed", "square", "blinking")


def pd_policy(gains: jnp.ndarray, obs: jnp.ndarray) -> jnp.ndarray:
    """The PD tracker as a policy on the observation; gains = (kp, kd)."""
    return pd_action(gains, obs_field(obs, "image_offset"), obs_field(obs, "offset_rate"))


_EVALUATORS: "weakref.WeakKeyDictionary[TrackingEnv, object]" = weakref.WeakKeyDictionary()


def pd_evaluator(env: TrackingEnv):
    """The env's compiled PD evaluator (make_evaluator with pd_policy), built once and reused."""
    if env not in _EVALUATORS:
        _EVALUATORS[env] = make_evaluator(env, pd_policy)
    return _EVALUATORS[env]


def evaluate_gains(env: TrackingEnv, gains: np.ndarray, scenario: str, episodes: int, seed: int) -> dict:
    """Per-gain, per-episode metrics (G, N) of PD gains (G, 2) on one scenario."""
    params = env.make_params(scenario_weights={scenario: 1.0})
    keys = scenario_keys(seed, scenario, episodes)
    return jax.device_get(pd_evaluator(env)(jnp.asarray(gains, jnp.float32), keys, params))


def pd_axes(config: Config) -> dict[str, tuple]:
    """The PD's gain grid (pd.tune_kp x pd.tune_kd) as axes of the classical policy, kff held at 0."""
    return {"kp": tuple(config.pd.tune_kp), "kd": tuple(config.pd.tune_kd), "kff": (0.0,)}


def pd_search_record(tuned: dict, averaged) -> dict:
    """pd.json's search of a PD's tune_gains result: grid (P, 2) of (kp, kd), objective averaged over `averaged`, ..."""
    search = search_record(tuned, averaged)
    search["grid"] = [point[:2] for point in search["grid"]]
    return search


def tune_pd(env: TrackingEnv, config: Config, scenarios=TUNING_SCENARIOS) -> tuple[np.ndarray, dict]:
    """The PD gains (kp, kd) of least mean image error averaged over scenarios, on the grid that widens at its edge."""
    tuned = tune_gains(env, config, classical_policy, pd_axes(config), scenarios)
    return np.asarray(tuned["targets"]["average"]["gains"][:2], np.float32), pd_search_record(tuned, scenarios)


def main(argv=None) -> int:
    """CLI: tune the PD on this plant and print default vs tuned errors per scenario."""
    enable_compilation_cache()
    parser = cli.Parser("python -m uavjax.pd_baseline", __doc__)
    parser.add_argument("--preset", help=f"one of {', '.join(PRESETS)} (default: the config file's preset, else "
                                          f"{DEFAULT_PRESET})")
    parser.add_argument("--config", help="TOML or JSON file of overrides (and its `preset`), applied after the preset")
    parser.add_argument("--set", nargs="*", default=[], metavar="SECTION.FIELD=VALUE", help="config overrides")
    parser.add_argument("--json", help="write the results to this JSON file")
    parser.add_argument("--ship", action="store_true",
                        help=f"tune every classical baseline and write it to the package's store ({SHIPPED_STORE})")
    return cli.run(parser, _pd_baseline_cli, argv)


def ship_baselines(config: Config) -> None:
    """Tunes (or loads) the config's classical baselines and writes them to the package's store."""
    config = override(config, [f"pd.baseline_store={SHIPPED_STORE}"])
    tuned = load_or_tune_baselines(make_env(config), config, None, log=print)
    for family in ("pd", "ff"):
        print(f"{family} average: {tuned[family]['average']['gains']}")
    print(f"stored in {SHIPPED_STORE}")


def _pd_baseline_cli(args) -> int:
    """The CLI's work on parsed arguments."""
    config = build_config(args.preset, args.config, args.set)
    if args.json:
        cli.writable_file(args.json, "--json")
    if args.ship:
        ship_baselines(config)
        return 0
    env = make_env(config)
    start = time.time()
    tuned, search = tune_pd(env, config)
    print(f"tuned PD gains kp={tuned[0]:.3f} kd={tuned[1]:.3f} "
          f"({len(search['grid'])} gain pairs x {len(TUNING_SCENARIOS)} scenarios x {config.pd.tune_episodes} "
          f"episodes, {time.time() - start:.1f} s)")
    default = np.array([config.pd.kp, config.pd.kd], np.float32)
    results = {"tuned_gains": tuned.tolist(), "default_gains": default.tolist(), "scenarios": {}}
    print(f"{'scenario':10s} {'PD':8s} {'mean err':>9s} {'rms y':>7s} {'rms z':>7s} {'arrival s':>9s} {'hold %':>7s} {'failed':>6s}")
    for scenario in TUNING_SCENARIOS:
        metrics = evaluate_gains(env, np.stack([default, tuned]), scenario, config.eval.episodes, config.eval.seed)
        results["scenarios"][scenario] = {}
        for index, label in enumerate(("default", "tuned")):
            m = {k: float(np.mean(v[index])) for k, v in metrics.items()}
            results["scenarios"][scenario][label] = m
            print(f"{scenario:10s} {label:8s} {m['mean_error']:9.4f} {m['rms_error_y']:7.4f} {m['rms_error_z']:7.4f} "
                  f"{m['arrival_time_s']:9.2f} {100 * m['hold_fraction']:7.1f} {m['failed']:6.2f}")
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(results, handle, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
