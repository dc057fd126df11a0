"""The one comparison of controllers: summary, PD_best, bound and headroom closed, and its markdown table."""

from __future__ import annotations

import numpy as np
import pytest

from uavjax.config import Config
from uavjax.evaluation import compare as cmp
from uavjax.evaluation.rollout import Trace
from uavjax.reporting import markdown

STEPS, EPISODES = 10, 3


def _trace(error: float, arrive_step: int | None = None) -> Trace:
    """A numpy Trace of constant image error `error` in y (zero from arrive_step on, if given)."""
    offset = np.zeros((STEPS, EPISODES, 2), np.float32)
    offset[..., 0] = error
    if arrive_step is not None:
        offset[arrive_step:, :, 0] = 0.0
    zeros = np.zeros((STEPS, EPISODES, 2), np.float32)
    return Trace(offset, zeros, zeros, zeros, np.ones((STEPS, EPISODES), np.float32), np.zeros(EPISODES, np.float32),
                 np.zeros(EPISODES, np.int32))


def _comparison():
    traces = {"RL": _trace(0.2, arrive_step=5), "PD default": _trace(0.3), "PD+FF per-scenario": _trace(0.2)}
    return {"square": {"traces": traces, "keys": None, "rl": ["RL"], "classical": ["PD default", "PD+FF per-scenario"]}}


def _bound(value, converged=EPISODES):
    """A bound loader of a stored bound `value` on every episode, converged on the first `converged`."""
    return lambda config, scenario, keys: {"bound": np.full(EPISODES, value),
                                           "converged": np.arange(EPISODES) < converged}


def test_summary_pd_best_bound_and_headroom_closed():
    summary = cmp.summarise(_comparison(), Config(), 0.04, bound_loader=_bound(0.05), causal_loader=None)
    entry = summary["square"]
    assert entry["controllers"]["RL"]["mean_error"] == pytest.approx(0.1)  # 0.2 for 5 of 10 steps
    assert entry["controllers"]["RL"]["steady_error"] == pytest.approx(0.0)  # after arrival
    assert entry["controllers"]["PD default"]["steady_error"] == pytest.approx(0.3)  # never arrives: whole mean
    assert entry["pd_best"] == "PD+FF per-scenario" and entry["bound"] == pytest.approx(0.05)
    assert entry["headroom_closed"]["RL"] == pytest.approx((0.2 - 0.1) / (0.2 - 0.05))


def test_no_bound_stored_gives_no_headroom():
    summary = cmp.summarise(_comparison(), Config(), 0.04, bound_loader=lambda c, s, k: None, causal_loader=None)
    assert summary["square"]["bound"] is None and summary["square"]["headroom_closed"] == {"RL": None}
    assert cmp.headroom_closed(0.2, 0.1, 0.2) is None  # a bound no better than the PD: undefined, not inf


def test_failed_steps_count_as_error_two():
    trace = _trace(0.1)
    trace = trace.replace(alive=np.concatenate([np.ones((4, EPISODES)), np.zeros((6, EPISODES))]).astype(np.float32))
    comparison = {"fixed": {"traces": {"PD default": trace}, "keys": None, "rl": [], "classical": ["PD default"]}}
    summary = cmp.summarise(comparison, Config(), 0.04, bound_loader=lambda c, s, k: None, causal_loader=None)
    assert summary["fixed"]["controllers"]["PD default"]["mean_error"] == pytest.approx((4 * 0.1 + 6 * 2.0) / 10)


def test_comparison_table_lists_every_controller_bound_and_headroom():
    summary = cmp.summarise(_comparison(), Config(), 0.04, bound_loader=_bound(0.05), causal_loader=None)
    lines = markdown.comparison_table(summary)
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    assert header == ["scenario", "RL", "PD default", "PD+FF per-scenario", "bound", "headroom closed"]
    cells = [c.strip() for c in lines[2].strip("|").split("|")]
    assert cells == ["square", "0.1000", "0.3000", "**0.2000**", "0.0500", "0.67"]
    steady = [c.strip() for c in markdown.comparison_table(summary, "steady_error")[2].strip("|").split("|")]
    assert steady[:4] == ["square", "0.0000", "0.3000", "**0.2000**"] and steady[4:] == ["", ""]


def test_a_bound_not_converged_everywhere_is_marked_in_the_table():
    summary = cmp.summarise(_comparison(), Config(), 0.04, bound_loader=_bound(0.05, converged=EPISODES - 1), causal_loader=None)
    assert summary["square"]["bound_converged"] == [EPISODES - 1, EPISODES]
    cells = [c.strip() for c in markdown.comparison_table(summary)[2].strip("|").split("|")]
    assert cells[4] == "0.0500*" and "marked *" in markdown.COMPARISON_NOTE


def test_a_stored_causal_bound_adds_its_columns_and_headroom():
    summary = cmp.summarise(_comparison(), Config(), 0.04, bound_loader=_bound(0.05),
                            causal_loader=_bound(0.15, converged=EPISODES - 2))
    entry = summary["square"]
    assert entry["causal_bound"] == pytest.approx(0.15) and entry["causal_converged"] == [EPISODES - 2, EPISODES]
    assert entry["headroom_closed_causal"]["RL"] == pytest.approx((0.2 - 0.1) / (0.2 - 0.15))  # 2: past the line
    lines = markdown.comparison_table(summary)
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    assert header[4:] == ["bound", "headroom closed", "causal bound", "headroom closed (causal)"]
    assert [c.strip() for c in lines[2].strip("|").split("|")][4:] == ["0.0500", "0.67", "0.1500*", "2.00"]


def test_a_controller_below_the_bound_makes_the_table_say_the_bound_is_stale():
    """A headroom above 1 means nothing (the bound is no bound): the table says how to recompute it instead."""
    summary = cmp.summarise(_comparison(), Config(), 0.04, bound_loader=_bound(0.15), causal_loader=None)
    assert summary["square"]["bound_beaten_by"] == ["RL"] and summary["square"]["headroom_closed"]["RL"] > 1
    cells = [c.strip() for c in markdown.comparison_table(summary)[2].strip("|").split("|")]
    assert cells[4:] == ["0.1500", markdown.BOUND_STALE] and "--recompute" in cells[5]
    fine = cmp.summarise(_comparison(), Config(), 0.04, bound_loader=_bound(0.05), causal_loader=None)
    assert fine["square"]["bound_beaten_by"] == []
