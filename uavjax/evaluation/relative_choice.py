"""Choosing an agent by its error relative to a classical reference, per scenario, at a bounded cost.

The reference of a residual run is its PD+FF prior, flown on the same validation episodes, scaled per
scenario by how far the prior is from the strongest classical tracker on the tuning episodes
(`evaluation.baselines.classical_factors`), so a ratio below 1 on every scenario estimates a win over the strongest
classical tracker of each, which is what the test asks.

The test asks one question per scenario: is the agent's mean image error below the strongest
classical tracker's on the same episodes? The choice here asks the same question of the
validation episodes: for each candidate, ratio_s = error_s(agent) / error_s(reference) per
scenario, and the candidate with the lowest worst-scenario ratio max_s ratio_s wins (so a win on
square cannot hide a loss on fixed, and blinking's larger raw errors do not outweigh fixed's).

Cost: successive halving. Every candidate is scored on the first `first_episodes` validation
episodes; the better half (by worst ratio) goes on to twice as many, and so on until the last
round scores the survivors on all `episodes` (the reference is always scored on the same
episodes, so every ratio is paired). Each round costs about the same, so the whole choice costs
log2(episodes / first_episodes) + 1 rounds of len(candidates) x first_episodes episodes.
"""

from __future__ import annotations

from typing import Callable

import numpy as np


def worst_ratio(errors: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """(P,) max over scenarios of errors (S, P) / reference (S,)."""
    errors, reference = np.asarray(errors, np.float64), np.asarray(reference, np.float64)
    if errors.ndim != 2 or reference.shape != (errors.shape[0],):
        raise ValueError(f"errors must be (S, P) and reference (S,), got {errors.shape} and {reference.shape}")
    return np.max(errors / np.maximum(reference[:, None], 1e-12), axis=0)


def halving_rounds(candidates: int, first_episodes: int, episodes: int) -> list[tuple[int, int]]:
    """[(survivors, episodes), ...]: half the candidates and twice the episodes each round, last at `episodes`."""
    if candidates < 1 or first_episodes < 1 or episodes < first_episodes:
        raise ValueError(f"need candidates >= 1 and 1 <= first_episodes <= episodes, got {candidates}, "
                         f"{first_episodes}, {episodes}")
    rounds, alive, count = [], candidates, first_episodes
    while count < episodes and alive > 1:
        rounds.append((alive, count))
        alive, count = max(1, (alive + 1) // 2), min(2 * count, episodes)
    rounds.append((alive, episodes))
    return rounds


def successive_halving(score: Callable[[np.ndarray, int], tuple[np.ndarray, np.ndarray]], candidates: int,
                       first_episodes: int, episodes: int) -> dict:
    """Runs the halving with score(candidate_indices, episodes) -> (errors (S, len), reference (S,)).

    Returns the chosen candidate, its worst ratio on the last round, and every round's record.
    """
    alive = np.arange(candidates)
    history = []
    for survivors, count in halving_rounds(candidates, first_episodes, episodes):
        alive = alive[:survivors]
        errors, reference = score(alive, count)
        ratios = worst_ratio(errors, reference)
        order = np.argsort(ratios, kind="stable")
        history.append({"episodes": count, "candidates": alive.tolist(), "worst_ratio": ratios.tolist(),
                        "errors": np.asarray(errors).tolist(), "reference": np.asarray(reference).tolist()})
        alive = alive[order]
    return {"chosen": int(alive[0]), "worst_ratio": float(np.min(history[-1]["worst_ratio"])), "rounds": history}


def last_snapshots(stage_of_agent: list[int], per_stage: int) -> np.ndarray:
    """Indices of the last `per_stage` snapshots of every stage, in pool order."""
    stages = np.asarray(stage_of_agent)
    keep = [np.flatnonzero(stages == s)[-per_stage:] for s in dict.fromkeys(stage_of_agent)]
    return np.sort(np.concatenate(keep)) if keep else np.zeros(0, np.int64)
