"""Learning variants x seeds against the classical yardstick, in one process (issue 15's measurement).

    python benchmarks/residual_sweep.py --size gpu --seeds 0 1 2 --json OUT.json     # one GPU
    python benchmarks/residual_sweep.py --size smoke --seeds 0                       # this CPU, seconds
    python benchmarks/residual_sweep.py --variant "mine=td3.gamma=0.95;train.updates_per_step=8"

For every (variant, seed): train (uavjax.train.train, evaluation off), score every pool snapshot
on validation episodes (their own seed stream) per scenario relative to the PD+FF prior on the same
episodes, choose the snapshot with the best worst-scenario ratio, and test it and the final agent
on the test episodes (the seed stream of uavjax.evaluate; also on random paths, which no agent
trains on) against every classical baseline of uavjax.evaluation.baselines (PD and PD+FF, tuned on
the average and per scenario on a widening grid) through the one comparison (evaluation/compare.py),
plus the PD tuned on the average, the PD tuned per scenario and the PD+FF (tanh) prior of the run.
"best classical" is the lowest classical test error on the scenario. One table row per launch and
scenario; the spread over seeds last. Training, selection and test seconds are reported apart.
"""

from __future__ import annotations

import itertools
import json
import pathlib
import shutil
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import jax  # noqa: E402
import numpy as np  # noqa: E402

from uavjax import cli  # noqa: E402
from uavjax.config import override  # noqa: E402
from uavjax.env.tracking import TrackingEnv  # noqa: E402
from uavjax.evaluation.baselines import (baseline_rows, classical_metrics, classical_policy,  # noqa: E402
                                         load_or_tune_baselines, tune_gains)
from uavjax.evaluation.compare import compare, summarise  # noqa: E402
from uavjax.evaluation.pd_tuning import (TUNING_SCENARIOS, evaluate_gains, pd_axes, pd_search_record,  # noqa: E402
                                         scenario_keys)
from uavjax.evaluation.selection import VALIDATION_SEED_OFFSET, score_on_keys  # noqa: E402
from uavjax.presets import RESIDUAL_SWEEP_SIZES, sized  # noqa: E402
from uavjax.training import checkpoint as ckpt  # noqa: E402
from uavjax.training.compile_cache import enable_compilation_cache  # noqa: E402
from uavjax.training.prior import PRIOR_POLICIES, tune_prior  # noqa: E402

SCENARIOS = ("fixed", "square", "blinking", "circle")  # validation (the training scenarios)
TEST_SCENARIOS = SCENARIOS + ("random",)  # test: random paths no agent trained on
# sizes: uavjax.presets.RESIDUAL_SWEEP_SIZES (on top of preset cpu-method); the variants add the rest
RESIDUAL = ["train.actor_prior=pd_ff", "reward.kind=linear", "reward.error_scale=0.05",
            "reward.termination_penalty=100", "td3.gamma=0.97", "td3.tau=0.01", "train.pd_mix_schedule=off"]
# the pieces the variant names are made of (benchmarks/RESULTS.md "Issue 15: why TD3 degraded its prior")
FM = ["curriculum.training_type=FM"]  # fixed then moving (multistage); no FM: fixed targets only (preset cpu-method)
ONE = FM + ["curriculum.schedule=one-stage"]  # all training scenarios from the start
BC1, LOG, LN = ["td3.prior_weight=1.0"], ["reward.precision_weight=1.0"], ["td3.critic_layer_norm=true"]
EMA = ["td3.actor_ema_rate=0.005"]
SOFT = ["td3.actor_squash=soft_clip"]  # the prior is then the clipped PD+FF itself below |0.9|
VARIANTS = {
    "method-default": FM,  # the method as shipped: exp+ach reward, PD-mixed exploration, gamma 0.99
    "residual-FM": RESIDUAL + FM,
    "residual-onestage": RESIDUAL + ONE,
    "residual-FM-bc1": RESIDUAL + FM + BC1,
    "residual-FM-bc0.2-warm": RESIDUAL + FM + ["td3.prior_weight=0.2", "td3.actor_start_updates=10000"],
    "residual-FM-slow-warm": RESIDUAL + FM + ["td3.actor_lr=3e-5", "td3.actor_start_updates=10000"],
    "residual-FM-bc1-quiet": RESIDUAL + FM + BC1 + ["td3.exploration_noise=0.05", "td3.policy_noise=0.05",
                                                    "td3.noise_clip=0.15"],
    "residual-FM-bc1-loud": RESIDUAL + FM + BC1 + ["td3.exploration_noise=0.25"],
    "residual-F-bc1": RESIDUAL + BC1,
    "residual-F-bc1-log": RESIDUAL + BC1 + LOG,
    "residual-F-bc1-log-ln": RESIDUAL + BC1 + LOG + LN,
    "residual-FM-bc1-split": RESIDUAL + FM + BC1 + ["td3.critic_split=true"],
    "residual-FM-bc1-log-ln": RESIDUAL + FM + BC1 + LOG + LN,
    "residual-FM-bc1-log-ln-split": RESIDUAL + FM + BC1 + LOG + LN + ["td3.critic_split=true"],
    "residual-one-bc1-log-ln": RESIDUAL + ONE + BC1 + LOG + LN,
    "residual-one-bc0.2-log-ln": RESIDUAL + ONE + ["td3.prior_weight=0.2"] + LOG + LN,
    "residual-one-bc0-log-ln": RESIDUAL + ONE + LOG + LN,
    "residual-one-bc1-log3-ln": RESIDUAL + ONE + BC1 + ["reward.precision_weight=3.0"] + LN,
    "residual-one-bc1-log-ln-ema": RESIDUAL + ONE + BC1 + LOG + LN + EMA,
    "residual-one-bc1-log-ln-ema-soft": RESIDUAL + ONE + BC1 + LOG + LN + EMA + SOFT,
    "plain-FM": [item for item in RESIDUAL if "actor_prior" not in item] + FM,
}

VARIANTS["default"] = VARIANTS["residual-one-bc1-log-ln-ema-soft"]  # the learning setup of preset cpu


def parse_variant(text: str) -> tuple[str, list[str]]:
    """'NAME=section.field=value;section.field=value' -> (NAME, [overrides])."""
    name, equals, sets = text.partition("=")
    if not name or not equals:
        raise SystemExit(f"error: --variant {text!r}: expected NAME=section.field=value[;...]")
    return name, [item for item in sets.split(";") if item]


def baselines(env, config, episodes: int, seed: int, pd_gains, per_scenario_pd, prior_gains, squash: str) -> dict:
    """Per scenario: mean error of PD tuned (average), PD tuned for the scenario, and the PD+FF prior (its squash)."""
    out = {}
    for scenario in SCENARIOS:
        keys = scenario_keys(seed, scenario, episodes)
        params = env.make_params(scenario_weights={scenario: 1.0})
        pd = evaluate_gains(env, np.stack([pd_gains, per_scenario_pd[scenario]]), scenario, episodes, seed)
        prior = classical_metrics(env, np.asarray(prior_gains)[None], keys, params, policy=PRIOR_POLICIES[squash])
        out[scenario] = {"pd_tuned": float(pd["mean_error"][0].mean()),
                         "pd_per_scenario": float(pd["mean_error"][1].mean()),
                         "pd_ff_prior": float(prior["mean_error"][0].mean())}
    return out


def tune_pds(env, config) -> tuple[np.ndarray, dict, dict]:
    """One widening-grid search of the PD: (gains tuned on the average of the tuning scenarios, their pd.json search,
    {scenario: gains tuned on it alone})."""
    tuned = tune_gains(env, config, classical_policy, pd_axes(config), SCENARIOS,
                       {"average": TUNING_SCENARIOS, **{s: (s,) for s in SCENARIOS}})
    gains = {target: np.asarray(entry["gains"][:2], np.float32) for target, entry in tuned["targets"].items()}
    return gains.pop("average"), pd_search_record(tuned, TUNING_SCENARIOS), gains


def score_pool(env, config, actors, episodes: int, seed: int) -> np.ndarray:
    """(S, P) mean error of every snapshot per scenario on scenario_keys(seed, ...), by selection's one scorer."""
    scores = score_on_keys(env, config, actors, {s: scenario_keys(seed, s, episodes) for s in SCENARIOS})
    return np.stack([scores[f"{s}/mean_error"] for s in SCENARIOS])


def run_one(name: str, sets: list[str], seed: int, size: str, shared: dict, work: pathlib.Path, episodes: int):
    """Train one (variant, seed), select by worst-scenario ratio to the prior, test; a result dict."""
    from uavjax.train import train

    config = sized(size, sets + [f"train.seed={seed}"], sizes=RESIDUAL_SWEEP_SIZES)
    prior = shared["priors"][config.td3.actor_squash]
    run_dir = work / f"{name}-s{seed}"
    shutil.rmtree(run_dir, ignore_errors=True)
    run_dir.mkdir(parents=True)
    ckpt.write_json(run_dir / "pd.json", {"tuned_gains": shared["pd_gains"].tolist(), "search": shared["pd_search"]})
    ckpt.write_json(run_dir / "prior.json", {"kind": "pd_ff", "gains": prior["gains"].tolist()})
    start = time.time()
    summary = train(config, run_dir, progress=False, evaluate=False)
    train_s = time.time() - start
    env = TrackingEnv(config)
    actors, info = ckpt.load_pool(run_dir)
    start = time.time()
    validation_seed = config.eval.seed + VALIDATION_SEED_OFFSET
    scores = score_pool(env, config, actors, episodes, validation_seed)  # (S, P)
    reference = np.array([[prior["validation"][s]["pd_ff_prior"]] for s in SCENARIOS])
    worst_ratio = (scores / reference).max(axis=0)
    chosen = int(np.argmin(worst_ratio))
    select_s = time.time() - start
    start = time.time()
    agents = {"selected": jax.tree.map(lambda x: x[chosen], actors), "final": jax.tree.map(lambda x: x[-1], actors)}
    rows_of = lambda scenario: baseline_rows(shared["tuned"], scenario, (config.pd.kp, config.pd.kd),  # noqa: E731
                                             shared["pd_gains"])
    comparison = summarise(compare(env, config, TEST_SCENARIOS, agents, rows_of, episodes), config, env.dt)
    test_s = time.time() - start
    return {"variant": name, "seed": seed, "squash": config.td3.actor_squash, "train_s": train_s, "select_s": select_s, "test_s": test_s,
            "env_steps": summary["env_steps"], "updates": summary["updates"], "agents": len(info),
            "chosen": chosen, "chosen_info": info[chosen], "chosen_worst_ratio_validation": float(worst_ratio[chosen]),
            "validation_ratio": {s: (scores[i] / reference[i]).round(4).tolist() for i, s in enumerate(SCENARIOS)},
            "test": {s: {"selected": entry["controllers"]["selected"]["mean_error"],
                         "final": entry["controllers"]["final"]["mean_error"],
                         "best_classical": entry["controllers"][entry["pd_best"]]["mean_error"],
                         "best_classical_name": entry["pd_best"],
                         "classical": {name: entry["controllers"][name]["mean_error"] for name in entry["classical"]}}
                     for s, entry in comparison.items()}}


def table(results: list[dict], references: dict) -> str:
    """Markdown: per launch and scenario the selected / final agent's test error and the baselines ({squash: ...})."""
    lines = ["| variant | seed | scenario | selected | final | PD tuned | PD per scen. | PD+FF prior | best classical "
             "| sel./best classical |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        for s in TEST_SCENARIOS:
            b = references[r["squash"]].get(s, {})
            cells = [f"{b[k]:.4f}" if k in b else "-" for k in ("pd_tuned", "pd_per_scenario", "pd_ff_prior")]
            test = r["test"][s]
            lines.append(f"| {r['variant']} | {r['seed']} | {s} | {test['selected']:.4f} | {test['final']:.4f} | "
                         f"{' | '.join(cells)} | {test['best_classical']:.4f} ({test['best_classical_name']}) | "
                         f"{test['selected'] / test['best_classical']:.3f} |")
    lines += ["", "| variant | seed | train s | select s | agents | chosen (stage, epoch) | env steps | updates |",
              "|---|---|---|---|---|---|---|---|"]
    for r in results:
        lines.append(f"| {r['variant']} | {r['seed']} | {r['train_s']:.1f} | {r['select_s']:.1f} | {r['agents']} | "
                     f"{r['chosen']} ({r['chosen_info']['stage']}, {r['chosen_info']['epoch']}) | {r['env_steps']} | "
                     f"{r['updates']} |")
    lines += ["", "| variant | scenario | selected mean +- std over seeds | ratio to best classical (worst seed) |",
              "|---|---|---|---|"]
    for name in dict.fromkeys(r["variant"] for r in results):
        rows = [r for r in results if r["variant"] == name]
        for s in TEST_SCENARIOS:
            values = np.array([r["test"][s]["selected"] for r in rows])
            ratios = values / np.array([r["test"][s]["best_classical"] for r in rows])
            lines.append(f"| {name} | {s} | {values.mean():.4f} +- {values.std():.4f} | {ratios.max():.3f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    """CLI entry point."""
    parser = cli.Parser("python benchmarks/residual_sweep.py", __doc__)
    parser.add_argument("--size", choices=sorted(RESIDUAL_SWEEP_SIZES), default="gpu")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--variants", nargs="*", default=None, help=f"names among {', '.join(VARIANTS)}")
    parser.add_argument("--variant", action="append", default=[], help="NAME=overrides;... (your own)")
    parser.add_argument("--episodes", type=int, default=None, help="validation and test episodes per scenario")
    parser.add_argument("--json", help="write every result here")
    args = parser.parse_args(argv)
    enable_compilation_cache()
    variants = {name: VARIANTS[name] for name in (args.variants if args.variants is not None else VARIANTS)}
    variants.update(parse_variant(text) for text in args.variant)
    episodes = args.episodes or (8 if args.size == "smoke" else 128)
    base = sized(args.size, sizes=RESIDUAL_SWEEP_SIZES)
    env = TrackingEnv(base)
    start = time.time()
    pd_gains, pd_search, per_scenario = tune_pds(env, base)  # "PD tuned" averages the tuning scenarios
    shared = {"pd_gains": pd_gains, "pd_search": pd_search, "priors": {},
              "tuned": load_or_tune_baselines(env, base, None, TEST_SCENARIOS)}  # the strongest classical trackers
    validation_seed = base.eval.seed + VALIDATION_SEED_OFFSET
    squashes = dict.fromkeys(sized(args.size, sets, sizes=RESIDUAL_SWEEP_SIZES).td3.actor_squash
                             for sets in variants.values())
    for squash in squashes:  # the prior of each actor squash the variants use, tuned and flown once
        prior_gains, _ = tune_prior(env, override(base, RESIDUAL + [f"td3.actor_squash={squash}"]))
        shared["priors"][squash] = {
            "gains": prior_gains,
            "validation": baselines(env, base, episodes, validation_seed, pd_gains, per_scenario, prior_gains, squash),
            "reference": baselines(env, base, episodes, base.eval.seed, pd_gains, per_scenario, prior_gains, squash)}
    tuning_s = time.time() - start
    references = {squash: prior["reference"] for squash, prior in shared["priors"].items()}
    prior_gains = {squash: prior["gains"].tolist() for squash, prior in shared["priors"].items()}
    print(f"# {jax.devices()[0].device_kind}  size {args.size}  tuning {tuning_s:.1f} s  PD {pd_gains.tolist()}  "
          f"PD+FF priors {prior_gains}  {episodes} episodes per scenario", flush=True)
    results = []
    with tempfile.TemporaryDirectory() as work:
        for (name, sets), seed in itertools.product(variants.items(), args.seeds):
            results.append(run_one(name, sets, seed, args.size, shared, pathlib.Path(work), episodes))
            r = results[-1]
            print(f"{name} seed {seed}: train {r['train_s']:.1f} s, select {r['select_s']:.1f} s, chosen {r['chosen']}"
                  f"/{r['agents']}: " + ", ".join(f"{s} {r['test'][s]['selected']:.4f}" for s in SCENARIOS), flush=True)
            if args.json:
                pathlib.Path(args.json).write_text(json.dumps({"reference": references, "results": results,
                                                               "pd_gains": pd_gains.tolist(),
                                                               "prior_gains": prior_gains}, indent=1))
    print(table(results, references))
    return 0


if __name__ == "__main__":
    sys.exit(main())
