"""Markdown tables, written once: the generic table and the comparison of controllers (a summary dict)."""

from __future__ import annotations


def row(cells) -> str:
    """One markdown table row."""
    return "| " + " | ".join(str(c) for c in cells) + " |"


def table(header, rows) -> list[str]:
    """A markdown table: header, separator and one line per row of cells."""
    return [row(header), row(["---"] * len(header))] + [row(r) for r in rows]


def number(value, digits: int = 4) -> str:
    """A float with `digits` decimals, "-" for None."""
    return "-" if value is None else f"{value:.{digits}f}"


def comparison_table(summary: dict, metric: str = "mean_error") -> list[str]:
    """Scenario rows x (RL agents, classical baselines, bound, headroom closed per RL agent; the causal bound and its
    headroom closed where any scenario has one) of compare.summarise."""
    from uavjax.evaluation.compare import BEATEN_KEY, BOUND_KEYS, causal_rows  # imported here: needs no JAX

    first = next(iter(summary.values()))
    rl = first["rl"]
    names = rl + [c for c in dict.fromkeys(c for s in summary.values() for c in s["classical"])]
    bounds = [(BOUND_KEYS[0], "bound", "headroom closed")]
    if any(entry.get(BOUND_KEYS[1][0]) is not None for entry in summary.values()):
        bounds.append((BOUND_KEYS[1], "causal bound", "headroom closed (causal)"))
    header = ["scenario"] + names
    for _, bound_name, closed_name in bounds:
        header += [bound_name] + [f"{closed_name}{f' ({n})' if len(rl) > 1 else ''}" for n in rl]
    rows = []
    for scenario, entry in summary.items():
        cells = [scenario]
        values = {name: entry["controllers"].get(name, {}).get(metric) for name in names}
        best = entry["pd_best"] if metric == "mean_error" else min(
            (n for n in causal_rows(entry["classical"]) if values.get(n) is not None), key=values.get, default=None)
        for name in names:
            cells.append(f"**{number(values[name])}**" if name == best else number(values[name]))
        for (mean_key, converged_key, closed_key), _, _ in bounds:
            converged = entry.get(converged_key)
            flag = "*" if converged and converged[0] < converged[1] else ""
            closed = entry.get(closed_key, {})
            stale = mean_key == BOUND_KEYS[0][0] and bool(entry.get(BEATEN_KEY))  # a causal bound may be passed
            cells.append(number(entry.get(mean_key)) + flag if metric == "mean_error" else "")
            cells += [(BOUND_STALE if stale else number(closed.get(n), 2)) if metric == "mean_error" else "" for n in rl]
        rows.append(cells)
    return table(header, rows)


# where a controller's error is below the stored bound, the bound is no bound: its headroom would read above 1
BOUND_STALE = "bound stale: recompute with python -m uavjax.bound --run RUN --agent --recompute"

COMPARISON_NOTE = ("Same test episodes for every controller; a failed step counts as error 2. Bold: the best classical "
                   "baseline (PD_best, by mean error; in other tables the lowest classical value). bound: the stored optimal-control bound (an upper bound on the optimum: a "
                   "feasible trajectory that knows the future; '-' where none is stored). headroom closed = "
                   "(PD_best - RL) / (PD_best - bound). A bound marked * did not converge on every episode: the "
                   "optimum may be lower, and headroom closed is then overstated. causal bound (where stored): the "
                   "same optimisation with no action prepared for a target jump it cannot foresee; on paths "
                   "without jumps it is the bound. Where any controller's error is below the stored bound, its headroom cells say "
                   "'bound stale' and the command that recomputes it (warm-started from the run's agent).")
