"""The experiment report: tables per scenario, boxplots, and a paragraph per claim of the method.

Reads only the results dict written by run_experiment.py (`python experiments/report.py DIR`
regenerates report.md and the figures from DIR/results.json).
"""

from __future__ import annotations

import json
import pathlib
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from uavjax.reporting import markdown  # noqa: E402

CONTROLLERS_PD = (("pd_tuned", "PD tuned"), ("pd_default", "PD default"))  # the reductions' references
BASELINES = CONTROLLERS_PD + (("pd_avg", "PD avg"), ("pd_per_scenario", "PD per-scenario"), ("pd_ff_avg", "PD+FF avg"),
                              ("pd_ff_per_scenario", "PD+FF per-scenario"),
                              ("mpc", "MPC"))  # rows where results.json has them (MPC's where stored or mpc.enabled)


def _seed_means(agent: dict, scenario: str, metric: str) -> np.ndarray:
    """(S,) per-seed mean over test episodes of the chosen agents."""
    return np.asarray(agent["test"][scenario]["rl"][metric]).mean(axis=-1)


def _pd_mean(results: dict, scenario: str, controller: str, metric: str) -> float:
    first = next(iter(results["agents"].values()))
    return float(np.mean(first["test"][scenario][controller][metric]))


def _reduction(rl: float, pd: float) -> float:
    return 100.0 * (pd - rl) / pd


def scenario_table(results: dict, scenario: str) -> list[str]:
    """Markdown rows: mean |error| in y and z, mean and steady-phase error, arrival, hold, reduction vs both PDs."""
    tuned = _pd_mean(results, scenario, "pd_tuned", "mean_error")
    default = _pd_mean(results, scenario, "pd_default", "mean_error")
    first = next(iter(results["agents"].values()))
    steady = "steady_error" in first["test"][scenario]["rl"]
    metrics = ["mean_error_y", "mean_error_z", "mean_error"] + (["steady_error"] if steady else [])
    header = ["agent type", "mean abs e_y", "mean abs e_z", "mean error"] + (["steady error"] if steady else []) + [
        "arrival s", "hold %", "failed", "vs PD tuned", "vs PD default"]
    rows = []
    for label, agent in results["agents"].items():
        cell = lambda m: (f"{_seed_means(agent, scenario, m).mean():.4f} "  # noqa: E731
                          f"± {_seed_means(agent, scenario, m).std():.4f}")
        error = _seed_means(agent, scenario, "mean_error").mean()
        rows.append([label] + [cell(m) for m in metrics] + [
            f"{_seed_means(agent, scenario, 'arrival_time_s').mean():.2f}",
            f"{100 * _seed_means(agent, scenario, 'hold_fraction').mean():.1f}",
            f"{_seed_means(agent, scenario, 'failed').mean():.2f}",
            f"{_reduction(error, tuned):+.0f}%", f"{_reduction(error, default):+.0f}%"])
    for key, name in [(k, n) for k, n in BASELINES if k in first["test"][scenario]]:
        m = lambda metric: _pd_mean(results, scenario, key, metric)  # noqa: E731
        rows.append([name] + [f"{m(metric):.4f}" for metric in metrics] + [
            f"{m('arrival_time_s'):.2f}", f"{100 * m('hold_fraction'):.1f}", f"{m('failed'):.2f}", "", ""])
    return [f"### {scenario}", ""] + markdown.table(header, rows) + [""]


def headroom_table(results: dict, causal: bool = False) -> list[str]:
    """Per agent type and scenario: headroom closed = (PD_best - RL) / (PD_best - bound), '-' where no bound is stored;
    causal: against the causal bound (no action prepared for a target jump it cannot foresee)."""
    scenarios = first_agent_scenarios(results)
    bounds = results.get("causal_bound" if causal else "bound") or {}
    best = {sc: strongest_classical(results, sc)[1] for sc in scenarios}
    rows = [["PD_best (best classical)"] + [f"{best[sc]:.4f}" for sc in scenarios],
            [f"{'causal bound' if causal else 'bound'} (stored)"] + [markdown.number(bounds.get(sc)) for sc in scenarios]]
    for label, agent in results["agents"].items():
        cells = [label]
        for sc in scenarios:
            rl, bound = float(_seed_means(agent, sc, "mean_error").mean()), bounds.get(sc)
            if bound is not None and min(rl, best[sc]) < bound:  # a controller below the bound: it is no bound
                cells.append(markdown.BOUND_STALE)
            else:
                cells.append("-" if bound is None or best[sc] <= bound else f"{(best[sc] - rl) / (best[sc] - bound):+.2f}")
        rows.append(cells)
    title, line = (("### Headroom closed against the causal bound", "the causal bound: the same optimisation with no "
                    "action prepared for a target jump it cannot foresee (on paths without jumps it is the bound)")
                   if causal else ("### Headroom closed", "the optimal-control bound: an upper bound on the optimum "
                                   "that knows the whole target path"))
    return [title, "", "(PD_best - RL) / (PD_best - bound) on the mean error: 0 = no better than the best classical "
            f"baseline, 1 = at the bound; {line}.", ""] + markdown.table(["agent type"] + scenarios, rows) + [""]


def boxplot(results: dict, scenario: str, path: pathlib.Path) -> pathlib.Path:
    """Per-episode mean image error of every agent type (all seeds pooled) and the two PDs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels, data = [], []
    first = next(iter(results["agents"].values()))
    for label, agent in results["agents"].items():
        labels.append(label)
        data.append(np.ravel(agent["test"][scenario]["rl"]["mean_error"]))
    for key, name in [(k, n) for k, n in BASELINES if k in first["test"][scenario]]:
        labels.append(name)
        data.append(np.ravel(first["test"][scenario][key]["mean_error"]))
    figure, axis = plt.subplots(figsize=(max(5.0, 0.55 * len(labels)), 3.6), dpi=100)
    axis.boxplot(data, showfliers=False)
    axis.set_xticks(range(1, len(labels) + 1), labels, rotation=60, ha="right", fontsize=7)
    axis.set_ylabel("episode mean image error")
    axis.set_title(f"{scenario} target: {len(results['seeds'])} seeds x episodes per agent type", fontsize=9)
    figure.tight_layout()
    figure.savefig(path)
    plt.close(figure)
    return path


def claims(results: dict) -> list[str]:
    """One paragraph per claim of the method, each saying whether our numbers support it."""
    agents = results["agents"]
    mean = lambda label, sc: float(_seed_means(agents[label], sc, "mean_error").mean())  # noqa: E731
    lines = ["## The method's claims against our measurements", ""]
    pairs = [(label, label.replace("multistage", "one-stage")) for label in agents
             if "multistage" in label and label.replace("multistage", "one-stage") in agents]
    for scenario in ("fixed", "square"):
        wins = [f"{m} {mean(m, scenario):.4f} vs {o} {mean(o, scenario):.4f}" for m, o in pairs]
        better = sum(mean(m, scenario) < mean(o, scenario) for m, o in pairs)
        lines.append(f"- **Multistage beats one-stage ({scenario}).** Multistage is better in {better} of "
                     f"{len(pairs)} reward settings: " + "; ".join(wins) + ".")
    better_blink = sum(mean(o, "blinking") < mean(m, "blinking") for m, o in pairs)
    lines.append(f"- **One-stage is best on the blinking target.** One-stage beats multistage in {better_blink} of "
                 f"{len(pairs)} reward settings on blinking.")
    for scenario in ("fixed", "square"):
        ranking = sorted(agents, key=lambda label: mean(label, scenario))
        lines.append(f"- **Exponential + achievement is best ({scenario}).** Best agent type: {ranking[0]} "
                     f"({mean(ranking[0], scenario):.4f}); FM-multistage-exp+ach ranks "
                     f"{ranking.index('FM-multistage-exp+ach') + 1 if 'FM-multistage-exp+ach' in ranking else 'n/a'} "
                     f"of {len(ranking)}.")
    for key, name in CONTROLLERS_PD:
        best = max(((label, sc, _reduction(mean(label, sc), _pd_mean(results, sc, key, "mean_error")))
                    for label in agents for sc in ("fixed", "square", "blinking")), key=lambda t: t[2])
        lines.append(f"- **Maximum error reduction against the {name} (paper: 86%).** {best[2]:.0f}% "
                     f"({best[0]} on {best[1]}).")
    lines += strongest_classical_claim(results)
    losses = [f"{label} on {sc} ({mean(label, sc):.4f} vs {_pd_mean(results, sc, 'pd_tuned', 'mean_error'):.4f})"
              for label in agents for sc in ("fixed", "square", "blinking")
              if mean(label, sc) >= _pd_mean(results, sc, "pd_tuned", "mean_error")]
    lines.append(f"- **Where RL does not beat the tuned PD** ({len(losses)} of {3 * len(agents)} agent type x "
                 f"scenario cells): " + ("; ".join(losses) if losses else "none") + ".")
    return lines + [""]


def has_yardstick(results: dict) -> bool:
    """Whether the results hold the tuned classical rows beyond the two PDs (older results have only those)."""
    first = next(iter(results["agents"].values()))
    return any(k in first["test"][first_agent_scenarios(results)[0]] for k, _ in BASELINES[2:])


def strongest_classical(results: dict, scenario: str) -> tuple[str, float]:
    """(name, mean test error) of the best classical row of a scenario (the yardstick; '' if none is stored)."""
    first = next(iter(results["agents"].values()))
    rows = [(name, _pd_mean(results, scenario, key, "mean_error")) for key, name in BASELINES
            if key in first["test"][scenario]]
    return min(rows, key=lambda row: row[1]) if rows else ("", float("nan"))


def strongest_classical_claim(results: dict) -> list[str]:
    """One line per scenario: the best agent type against the strongest classical baseline (not the method's claim:
    the yardstick a learned tracker has to beat)."""
    if not has_yardstick(results):
        return []
    cells = []
    for scenario in first_agent_scenarios(results):
        name, classical = strongest_classical(results, scenario)
        label, rl = min(((label, float(_seed_means(agent, scenario, "mean_error").mean()))
                         for label, agent in results["agents"].items()), key=lambda row: row[1])
        cells.append(f"{scenario}: {label} {rl:.4f} vs {name} {classical:.4f} ({_reduction(rl, classical):+.1f}%)")
    return ["- **Against the strongest classical baseline** (the best of every PD and PD+FF row, per scenario; "
            "positive: the agent type is better): " + "; ".join(cells) + "."]


def first_agent_scenarios(results: dict) -> list[str]:
    """The test scenarios of the results (fixed, square, blinking in older results; also circle, random now)."""
    return list(next(iter(results["agents"].values()))["test"])


def write_report(results: dict, out: pathlib.Path) -> pathlib.Path:
    """Writes out/report.md and out/box_<scenario>.png from a results dict."""
    out = pathlib.Path(out)
    figures = [boxplot(results, sc, out / f"box_{sc}.png") for sc in first_agent_scenarios(results)]
    lines = ["# Experiment report", "",
             *([f"Command: `{results['command']}`."] if results.get("command") else []),
             f"Device: {results['device']}, jax {results['jax']}; seeds {results['seeds']}; size preset "
             f"'{results['size']}' ({json.dumps(results['config'])}); wall-clock {results.get('wall_s', 0):.0f} s.",
             *([f"{results['learner']['label']}: the project's learner, preset '{results['learner']['preset']}' "
                f"(uavjax.presets.learner_config; one `uavjax.train` run per seed in {results['learner']['runs']})."]
               if "learner" in results else []),
             f"Tuned PD gains kp={results['pd_gains'][0]:.2f}, kd={results['pd_gains'][1]:.2f}; default "
             f"kp={results['pd_default'][0]}, kd={results['pd_default'][1]}.",
             "Errors are normalized image-plane offsets (1 = image edge; 0.01 is about 1.3 cm at the 2 m "
             "standoff), averaged over each 8 s test episode including the initial transient; cells are "
             "mean ± standard deviation over seeds of each seed's chosen agent. Reductions are of the mean "
             "error, relative to each PD (positive: RL better).", ""]
    lines += claims(results)
    lines += ["## Tables", ""]
    for scenario in first_agent_scenarios(results):
        lines += scenario_table(results, scenario)
    if has_yardstick(results):
        lines += headroom_table(results)
        if any(v is not None for v in (results.get("causal_bound") or {}).values()):
            lines += headroom_table(results, causal=True)
    lines += ["## Figures", ""] + [f"![{p.stem}]({p.name})" for p in figures] + [""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


if __name__ == "__main__":
    directory = pathlib.Path(sys.argv[1])
    print(write_report(json.loads((directory / "results.json").read_text()), directory))
