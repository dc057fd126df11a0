"""env.lost_terminates=False: a lost target no longer ends the episode (the policy can learn to search or hold);
leaving the volume still does, with the termination penalty. One rule (uavjax/env/limits.episode_status) on
both backends."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uavjax.config import Config, override
from uavjax.env.limits import episode_status
from uavjax.env.tracking import TrackingEnv

DT = 0.04
LOST_SECONDS = 0.4
# the target steps 2 m to the side at 0.4 s (out of the hovering UAV's view) and stays there
CSV_TEXT = "t,y,z\n0,0.0,0.0\n0.4,0.0,0.0\n0.44,2.0,0.0\n20,2.0,0.0\n"


@pytest.mark.parametrize("xp", [np, jnp], ids=["numpy", "jax"])
@pytest.mark.parametrize("lost_terminates", [True, False])
def test_episode_status_lost_rule(xp, lost_terminates):
    env = override(Config(), {"env": {"lost_seconds": LOST_SECONDS, "lost_terminates": lost_terminates}}).env
    hover = xp.asarray([0.0, 0.0, env.hover_height_m]), xp.asarray([1.0, 0.0, 0.0, 0.0])
    lost_s, held_s = xp.asarray(0.0), xp.asarray(0.0)
    flags = []
    for _ in range(15):  # never detected
        status = episode_status(lost_s, held_s, xp.asarray(False), xp.asarray(1.5), *hover, xp.asarray(False), DT, env)
        lost_s, held_s = status.lost_s, status.held_s
        flags.append((bool(status.lost), bool(status.failed), bool(status.terminated)))
    lost, failed, terminated = np.array(flags).T
    first = int(np.argmax(lost))
    assert lost[first:].all() and abs((first + 1) * DT - LOST_SECONDS) <= DT + 1e-6  # lost from lost_seconds on
    np.testing.assert_array_equal(failed, lost & lost_terminates)
    np.testing.assert_array_equal(terminated, lost & lost_terminates)
    away = xp.asarray([0.0, 10.0, env.hover_height_m])  # out of the flight volume: fails either way
    status = episode_status(lost_s, held_s, xp.asarray(True), xp.asarray(0.1), away, hover[1], xp.asarray(False), DT, env)
    assert bool(status.out_of_bounds) and bool(status.failed) and bool(status.terminated) and not bool(status.lost)


@pytest.mark.slow  # one env compile: ~35 s on the 2-core CPU
def test_env_continues_after_the_target_is_lost(tmp_path):
    csv_path = tmp_path / "jump.csv"
    csv_path.write_text(CSV_TEXT)
    config = override(Config(), {"env": {"lost_seconds": LOST_SECONDS, "lost_terminates": False, "episode_seconds": 3.2,
                                         "trajectory_csv": str(csv_path), "scenario_weights": {"csv": 1.0}}})
    env = TrackingEnv(config)
    state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), 2))
    step = jax.jit(jax.vmap(env.step))
    rows = []
    actions = jnp.array([[0.0, 0.0], [-1.0, 0.0]])  # hover (target lost, kept), fly -y (leaves the volume at -2.5 m)
    for _ in range(env.episode_steps):
        state = step(state, actions)
        rows.append({k: np.asarray(v) for k, v in (("lost", state.metrics["lost"]), ("done", state.done),
                                                   ("terminated", state.info["terminated"]),
                                                   ("failed", state.info["failed"]),
                                                   ("penalty", state.metrics["reward/termination"]),
                                                   ("in_view", state.obs[:, -1]),
                                                   ("out", state.metrics["out_of_bounds"]))})
    r = {k: np.stack([row[k] for row in rows]) for k in rows[0]}  # (T, 2)
    hover = slice(None), 0
    assert r["lost"][hover].sum() > 10  # lost for most of the episode ...
    assert r["in_view"][hover][-1] == 0
    np.testing.assert_array_equal(r["terminated"][hover], 0.0)  # ... and never ended by it
    np.testing.assert_array_equal(r["failed"][hover], 0.0)
    np.testing.assert_array_equal(r["penalty"][hover], 0.0)
    assert r["done"][hover][-1] == 1 and r["done"][hover][:-1].sum() == 0  # only the time limit ends it
    # flying -y the UAV loses the target too, but what ends its episode is leaving the volume, with the penalty
    end = int(np.argmax(r["terminated"][:, 1] > 0))
    assert r["terminated"][end, 1] == 1 and r["out"][end, 1] == 1 and r["lost"][:end, 1].sum() > 0
    assert r["penalty"][end, 1] == -config.reward.termination_penalty and r["penalty"][:end, 1].sum() == 0
