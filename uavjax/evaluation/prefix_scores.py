"""Validation errors over growing prefixes of one episode list, each (agent, episode) flown once.

Successive halving (relative_choice.py) asks for every survivor's mean error over the first n
validation episodes, with n doubling each round. Here the episode keys of a scenario are one
fixed list, every round's episodes are a prefix of it, and a survivor's mean over 2n episodes is
its stored sum over the first n plus the n new ones: no episode is flown twice. The new (agent,
episode) pairs of a round are flown as a flat batch in chunks of one fixed size (the last chunk
padded by repeating its last pair), so every round, scenario and reference reuse one compiled
program instead of compiling one per (agents, episodes) shape.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from uavjax.evaluation.rollout import run_episodes
from uavjax.evaluation.tracking_metrics import episode_metrics


def pair_evaluator(env, policy: Callable):
    """jit(fn(params (M, ...), keys (M,), env_params) -> mean image error (M,)): one episode per (params, key) pair."""

    def one(policy_params, key, env_params):
        trace = run_episodes(env, policy, policy_params, key[None], env_params)
        return episode_metrics(trace, env.config.env.tolerance, env.dt)["mean_error"][0]

    return jax.jit(jax.vmap(one, in_axes=(0, 0, None)))


class PrefixScores:
    """Sums of each agent's validation error per scenario over the prefix of episodes flown so far."""

    def __init__(self, evaluate: Callable, agents, keys_by_scenario: dict, params_by_scenario: dict, chunk: int,
                 place: Callable = lambda tree: tree):
        """agents: stacked actor params (A, ...); keys_by_scenario: {scenario: keys (N,)}; chunk: pairs per call."""
        if chunk < 1:
            raise ValueError(f"chunk must be positive, got {chunk}")
        self.evaluate, self.agents, self.keys, self.params = evaluate, agents, keys_by_scenario, params_by_scenario
        self.chunk, self.place = chunk, place
        count = jax.tree.leaves(agents)[0].shape[0]
        self.sums = {s: np.zeros(count) for s in keys_by_scenario}
        self.flown = np.zeros(count, np.int64)  # episodes flown per agent (the same prefix on every scenario)
        self.pairs_flown = 0

    def mean_errors(self, rows, episodes: int) -> np.ndarray:
        """(S, len(rows)) mean error of the given agents over the first `episodes` validation episodes."""
        rows = np.asarray(rows, np.int64)
        longest = min(len(k) for k in self.keys.values())
        if episodes > longest:
            raise ValueError(f"asked for {episodes} episodes, the validation lists hold {longest}")
        need = [(row, episode) for row in rows for episode in range(self.flown[row], episodes)]
        if need:
            agent_index = np.array([row for row, _ in need])
            episode_index = np.array([episode for _, episode in need])
            for scenario, keys in self.keys.items():
                errors = self._fly(agent_index, keys[episode_index], self.params[scenario])
                np.add.at(self.sums[scenario], agent_index, errors)
            self.flown[rows] = np.maximum(self.flown[rows], episodes)
            self.pairs_flown += len(need)
        return np.stack([self.sums[s][rows] / episodes for s in self.keys])

    def _fly(self, agent_index: np.ndarray, keys: jax.Array, env_params) -> np.ndarray:
        """Mean error of each (agent, key) pair, in chunks of self.chunk pairs."""
        out = []
        for start in range(0, len(agent_index), self.chunk):
            block = agent_index[start:start + self.chunk]
            block_keys = keys[start:start + self.chunk]
            pad = self.chunk - len(block)
            block = np.concatenate([block, np.repeat(block[-1:], pad)])
            block_keys = jnp.concatenate([block_keys, jnp.repeat(block_keys[-1:], pad, axis=0)])
            params = jax.tree.map(lambda x: np.asarray(x)[block], self.agents)
            errors = self.evaluate(self.place(params), self.place(block_keys), env_params)
            out.append(np.asarray(jax.device_get(errors))[:len(block) - pad])
        return np.concatenate(out)
