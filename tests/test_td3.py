"""TD3: exact critic targets, delayed actor / Polyak schedule, probe environments, jit and vmap.

XLA compilation dominates the run time on CPU, so the tests share a few agents and jitted
functions (cached by config) and draw their data with numpy.
"""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uavjax.config import TD3Config
from uavjax.training.replay import replay_init, replay_insert, replay_sample
from uavjax.td3 import losses
from uavjax.td3 import NUM_CRITICS, TD3State, Transition, example_transition, make_optimizer, make_td3

OBS, ACT = 3, 2  # sizes of the non-probe tests
BASE = TD3Config(hidden_sizes=(16, 16), actor_lr=1e-3, critic_lr=1e-3, batch_size=32, gamma=0.9, tau=0.1)
PROBE = TD3Config(hidden_sizes=(32, 32), actor_lr=3e-3, critic_lr=1e-3, batch_size=64, gamma=0.9, tau=0.1)
PROBE_ROWS, PROBE_UPDATES = 512, 2000
SEEDS = 4  # batch of the vmapped init
METRICS = {"critic_loss", "actor_loss", "q_mean", "target_q_mean"}


@functools.lru_cache(maxsize=None)
def _agent(config: TD3Config, obs_dim: int = OBS, act_dim: int = ACT):
    """One agent per config with its jitted functions (so each compiles once per session)."""
    td3 = make_td3(config, obs_dim, act_dim)
    return td3, {
        "update": jax.jit(td3.update),
        "update_many": jax.jit(td3.update_many, static_argnames=("sample_fn", "num_updates")),
        "critic_target": jax.jit(td3.critic_target),
        "target_action": jax.jit(td3.target_action),
        "critic_values": jax.jit(td3.critic_values),
        "act": jax.jit(td3.act),
        "explore": jax.jit(td3.explore),
    }


@functools.lru_cache(maxsize=None)
def _vmapped_init(hidden_sizes, obs_dim: int, act_dim: int):
    """jit(vmap(init)) of an agent with these sizes; init reads no other config field."""
    td3 = make_td3(TD3Config(hidden_sizes=hidden_sizes), obs_dim, act_dim)
    return jax.jit(jax.vmap(td3.init))


def _init(config: TD3Config, key, obs_dim: int = OBS, act_dim: int = ACT) -> TD3State:
    """Initial state (no gradient clipping), sharing one compiled vmapped init across configs."""
    assert config.max_grad_norm == 0
    keys = jnp.broadcast_to(key, (SEEDS,) + key.shape)  # same batch shape as the vmap tests
    return _first(_vmapped_init(config.hidden_sizes, obs_dim, act_dim)(keys))


_first = jax.jit(lambda tree: jax.tree.map(lambda leaf: leaf[0], tree))  # one program, not one per leaf


def _device(tree):
    """numpy leaves -> float32 device arrays (a plain transfer, no per-shape conversion program)."""
    return jax.tree.map(lambda leaf: jnp.asarray(np.asarray(leaf, np.float32)), tree)


def _leaves_equal(a, b) -> bool:
    a_leaves, b_leaves = jax.tree.leaves(a), jax.tree.leaves(b)
    assert len(a_leaves) == len(b_leaves)
    return all(np.array_equal(x, y) for x, y in zip(a_leaves, b_leaves))


def _random_batch(seed, n, obs_dim=OBS, act_dim=ACT) -> Transition:
    rng = np.random.default_rng(seed)
    return _device(Transition(
        obs=rng.normal(size=(n, obs_dim)),
        action=rng.uniform(-1, 1, (n, act_dim)),
        reward=rng.normal(size=n),
        next_obs=rng.normal(size=(n, obs_dim)),
        terminated=(rng.uniform(size=n) < 0.3).astype(np.float64),
    ))


SAMPLER_TRACES = []  # _sample appends once each time update_many's scan body is traced


def _sample(buffer, key):
    SAMPLER_TRACES.append(1)
    return replay_sample(buffer, key, PROBE.batch_size)


# ----------------------------------------------------------------------------- critic target


def _constant_params(state, actor_bias, critic_biases):
    """Parameters whose networks ignore their inputs: all kernels zero, chosen output biases."""
    zero = lambda tree: jax.tree.map(jnp.zeros_like, tree)
    actor = zero(state.actor_params)
    last = actor["params"]["MLP_0"]["Dense_2"]
    last["bias"] = jnp.full_like(last["bias"], actor_bias)
    critic = zero(state.critic_params)
    critic["params"]["MLP_0"]["Dense_2"]["bias"] = _device(np.asarray(critic_biases)[:, None])
    return actor, critic


NOISELESS = dataclasses.replace(BASE, policy_noise=0.0)
NOISY = dataclasses.replace(BASE, policy_noise=5.0, noise_clip=0.3)


@pytest.mark.parametrize("config", [NOISELESS, NOISY], ids=["noiseless", "noisy"])
def test_critic_target_termination_and_truncation_exact(config):
    _, fns = _agent(config)
    actor, critic = _constant_params(_init(config, jax.random.PRNGKey(0)), 0.2, [2.0, 3.0])
    batch = Transition(  # Q1' = 2, Q2' = 3 everywhere; gamma = 0.9
        obs=jnp.zeros((3, OBS)), action=jnp.zeros((3, ACT)),
        reward=jnp.array([0.5, -1.0, 0.25]),
        next_obs=jnp.ones((3, OBS)),
        terminated=jnp.array([1.0, 0.0, 0.0]),  # terminal, time-limit truncation, ordinary step
    )
    y = fns["critic_target"](actor, critic, batch, jax.random.PRNGKey(3))
    np.testing.assert_allclose(y, [0.5, -1.0 + 0.9 * 2.0, 0.25 + 0.9 * 2.0], rtol=0, atol=1e-6)


def _numpy_mlp(layers, x, out):
    """Reference forward pass: relu hidden layers, linear last layer, numpy float64."""
    for i, (kernel, bias) in enumerate(layers):
        x = x @ np.asarray(kernel, np.float64) + np.asarray(bias, np.float64)
        if i < len(layers) - 1:
            x = np.maximum(x, 0.0)
    return out(x)


def test_critic_target_matches_hand_computation_with_random_params():
    _, fns = _agent(NOISELESS)
    state = _init(NOISELESS, jax.random.PRNGKey(7))
    batch = _random_batch(8, 6).replace(terminated=jnp.array([1.0, 0.0, 1.0, 0.0, 0.0, 1.0]))
    with jax.default_matmul_precision("highest"):  # GPUs default to TF32 for float32 matmuls
        y = fns["critic_target"](state.actor_params, state.critic_params, batch, jax.random.PRNGKey(9))

    def layers(tree, index=None):
        dense = tree["params"]["MLP_0"]
        pick = (lambda a: a) if index is None else (lambda a: a[index])
        return [(pick(dense[f"Dense_{i}"]["kernel"]), pick(dense[f"Dense_{i}"]["bias"])) for i in range(3)]

    next_obs = np.asarray(batch.next_obs, np.float64)
    next_action = _numpy_mlp(layers(state.actor_params), next_obs, np.tanh)
    joint = np.concatenate([next_obs, next_action], axis=1)
    q = [_numpy_mlp(layers(state.critic_params, i), joint, lambda v: v[:, 0]) for i in range(2)]
    expected = np.asarray(batch.reward) + 0.9 * (1 - np.asarray(batch.terminated)) * np.minimum(*q)
    assert not np.allclose(q[0], q[1])  # the min really selects between two different critics
    np.testing.assert_allclose(y, expected, rtol=1e-5, atol=1e-5)
    terminal = np.asarray(batch.terminated) == 1
    np.testing.assert_allclose(np.asarray(y)[terminal], np.asarray(batch.reward)[terminal], atol=1e-7)


def test_target_policy_smoothing_is_clipped():
    _, fns = _agent(NOISY)
    state = _init(NOISY, jax.random.PRNGKey(0))
    next_obs = _device(3 * np.random.default_rng(1).normal(size=(500, OBS)))
    clean = np.asarray(fns["act"](state.target_actor_params, next_obs))
    smoothed = np.asarray(fns["target_action"](state.target_actor_params, next_obs, jax.random.PRNGKey(2)))
    assert smoothed.shape == (500, ACT)
    assert np.max(np.abs(smoothed)) <= 1.0
    shift = np.abs(smoothed - clean)
    assert shift.max() <= 0.3 + 1e-6
    inside = np.abs(clean) < 0.7  # a +-0.3 shift cannot leave [-1, 1] there
    at_clip = np.isclose(shift[inside], 0.3, atol=1e-6).mean()
    assert 0.9 < at_clip < 1.0  # N(0, 5) noise exceeds 0.3 about 95% of the time


# ----------------------------------------------------------------------------- schedule


def _with_fresh_optimizers(state: TD3State, config: TD3Config) -> TD3State:
    """Replaces the optimiser states by fresh ones for config (e.g. with gradient clipping)."""
    actor_opt = make_optimizer(config.actor_lr, config.max_grad_norm)
    critic_opt = make_optimizer(config.critic_lr, config.max_grad_norm)
    return state.replace(actor_opt_state=actor_opt.init(state.actor_params),
                         critic_opt_state=critic_opt.init(state.critic_params))


@pytest.mark.parametrize("delay, max_grad_norm", [(2, 0.0), (3, 0.5)])
def test_delayed_actor_and_polyak_targets(delay, max_grad_norm):
    tau = BASE.tau
    config = dataclasses.replace(BASE, policy_delay=delay, max_grad_norm=max_grad_norm)
    td3, fns = _agent(config)
    state = _with_fresh_optimizers(_init(BASE, jax.random.PRNGKey(0)), config)
    assert jax.tree.structure(jax.eval_shape(td3.init, jax.random.PRNGKey(0))) == jax.tree.structure(state)
    batch = _random_batch(1, 32)
    for step in range(1, 2 * delay + 1):
        new, metrics = fns["update"](state, batch, jax.random.PRNGKey(100 + step))
        assert int(new.update_count) == step
        assert set(metrics) == METRICS and all(np.ndim(v) == 0 for v in metrics.values())
        assert not _leaves_equal(new.critic_params, state.critic_params)  # critic every step
        if step % delay:
            assert _leaves_equal(new.actor_params, state.actor_params)
            assert _leaves_equal(new.actor_opt_state, state.actor_opt_state)
            assert _leaves_equal(new.target_actor_params, state.target_actor_params)
            assert _leaves_equal(new.target_critic_params, state.target_critic_params)
        else:
            assert not _leaves_equal(new.actor_params, state.actor_params)
            assert not _leaves_equal(new.actor_opt_state, state.actor_opt_state)
            for got, online, old in (
                (new.target_actor_params, new.actor_params, state.target_actor_params),
                (new.target_critic_params, new.critic_params, state.target_critic_params),
            ):
                assert not _leaves_equal(got, old)
                jax.tree.map(
                    lambda g, o, p: np.testing.assert_allclose(g, (1 - tau) * p + tau * o, rtol=1e-6, atol=1e-7),
                    got, online, old,
                )
        state = new
    # adam's step count advanced once per delayed actor step only
    counts = [leaf for leaf in jax.tree.leaves(state.actor_opt_state) if leaf.dtype == jnp.int32]
    assert counts and all(int(c) == 2 for c in counts)


def test_averaged_actor_is_a_polyak_average_of_the_actor_and_the_actor_itself_at_rate_zero():
    """td3.actor_ema_rate r: averaged <- (1 - r) averaged + r actor on each actor step; r = 0: averaged = actor."""
    batch = _random_batch(2, 32)
    for rate in (0.0, 0.25):
        config = dataclasses.replace(BASE, policy_delay=1, actor_ema_rate=rate)
        _, fns = _agent(config)
        state = _init(BASE, jax.random.PRNGKey(0))
        assert _leaves_equal(state.averaged_actor_params, state.actor_params)
        for step in range(3):
            new, _ = fns["update"](state, batch, jax.random.PRNGKey(200 + step))
            expected = (new.actor_params if rate == 0 else
                        jax.tree.map(lambda o, p: (1 - rate) * p + rate * o, new.actor_params, state.averaged_actor_params))
            jax.tree.map(lambda g, e: np.testing.assert_allclose(g, e, rtol=1e-6, atol=1e-7),
                         new.averaged_actor_params, expected)
            state = new
        assert _leaves_equal(state.averaged_actor_params, state.actor_params) == (rate == 0)


def test_vmap_init_gives_distinct_seeds():
    states = _vmapped_init(BASE.hidden_sizes, OBS, ACT)(jax.random.split(jax.random.PRNGKey(0), SEEDS))
    kernel = np.asarray(states.actor_params["params"]["MLP_0"]["Dense_0"]["kernel"])
    assert kernel.shape == (4, OBS, 16)
    for i in range(4):
        for j in range(i + 1, 4):
            assert not np.allclose(kernel[i], kernel[j])
    critic_kernel = np.asarray(states.critic_params["params"]["MLP_0"]["Dense_0"]["kernel"])
    assert critic_kernel.shape == (4, NUM_CRITICS, OBS + ACT, 16)
    assert not np.allclose(critic_kernel[:, 0], critic_kernel[:, 1])  # twin critics differ
    assert _leaves_equal(states.target_actor_params, states.actor_params)
    assert _leaves_equal(states.target_critic_params, states.critic_params)
    np.testing.assert_array_equal(states.update_count, [0, 0, 0, 0])
    assert isinstance(states, TD3State)


def test_update_under_vmap_keeps_the_delay_per_seed():
    td3, _ = _agent(BASE)  # policy_delay 2: lax.cond becomes a select under vmap
    states = _vmapped_init(BASE.hidden_sizes, OBS, ACT)(jax.random.split(jax.random.PRNGKey(0), SEEDS))
    update = jax.jit(jax.vmap(td3.update, in_axes=(0, None, 0)))
    batch = _random_batch(1, 16)
    first, metrics = update(states, batch, jax.random.split(jax.random.PRNGKey(2), SEEDS))
    second, _ = update(first, batch, jax.random.split(jax.random.PRNGKey(3), SEEDS))
    np.testing.assert_array_equal(second.update_count, [2] * SEEDS)
    assert all(v.shape == (SEEDS,) and np.all(np.isfinite(v)) for v in metrics.values())
    assert len(set(np.asarray(metrics["critic_loss"]).tolist())) == SEEDS  # seeds stay independent
    assert _leaves_equal(first.actor_params, states.actor_params)
    assert _leaves_equal(first.target_critic_params, states.target_critic_params)
    assert not _leaves_equal(second.actor_params, first.actor_params)
    kernel = lambda s: np.asarray(s.actor_params["params"]["MLP_0"]["Dense_0"]["kernel"])
    assert all(not np.allclose(kernel(second)[i], kernel(first)[i]) for i in range(SEEDS))


# ----------------------------------------------------------------------------- jit and acting


def test_update_many_compiles_once():
    """Two calls with equal shapes trace once (it may already be compiled by a probe test)."""
    _, fns = _agent(PROBE, 1, 1)
    state = _init(PROBE, jax.random.PRNGKey(0), 1, 1)
    empty = replay_init(example_transition(1, 1), PROBE_ROWS)
    before = len(SAMPLER_TRACES)
    for i in range(2):
        rows = _random_batch(10 + i, PROBE_ROWS // 2, 1, 1)  # half full, different data each call
        state, metrics = fns["update_many"](state, _sample, replay_insert(empty, rows),
                                            jax.random.PRNGKey(20 + i), PROBE_UPDATES)
        if i == 0:
            after_first = len(SAMPLER_TRACES)
    assert after_first - before <= 1
    assert len(SAMPLER_TRACES) == after_first  # the second call did not trace again
    assert int(state.update_count) == 2 * PROBE_UPDATES
    assert set(metrics) == METRICS and all(np.ndim(v) == 0 and np.isfinite(v) for v in metrics.values())


def test_act_and_explore_shapes_and_bounds():
    _, fns = _agent(BASE)  # exploration_noise 0.1
    params = _init(BASE, jax.random.PRNGKey(0)).actor_params
    rng = np.random.default_rng(1)
    obs = _device(10 * rng.normal(size=(7, 5, OBS)))  # any leading shape
    with jax.default_matmul_precision("highest"):  # GPUs default to TF32 for float32 matmuls
        action = fns["act"](params, obs)
        single = fns["act"](params, obs[0, 0])
    assert action.shape == (7, 5, ACT) and float(jnp.max(jnp.abs(action))) <= 1.0
    np.testing.assert_allclose(single, action[0, 0], rtol=1e-5, atol=1e-6)
    small_obs = _device(0.01 * rng.normal(size=(4000, OBS)))  # actions inside
    clean = fns["act"](params, small_obs)
    noisy = fns["explore"](params, small_obs, jax.random.PRNGKey(3))
    assert float(jnp.max(jnp.abs(noisy))) <= 1.0
    np.testing.assert_allclose(np.std(np.asarray(noisy - clean)), 0.1, rtol=0.05)
    assert not np.allclose(noisy, fns["explore"](params, small_obs, jax.random.PRNGKey(4)))
    loud = fns["explore"](params, small_obs * 1000, jax.random.PRNGKey(5))  # saturated actor
    assert float(jnp.max(jnp.abs(loud))) <= 1.0


# ----------------------------------------------------------------------------- probe environments
# Each probe is an array of PROBE_ROWS transitions in a replay buffer; all share one compiled
# update_many (obs_dim = act_dim = 1, gamma = 0.9).


def _train_probe(obs, action, reward, next_obs, terminated, seed=0):
    """Runs PROBE_UPDATES TD3 updates on the given (PROBE_ROWS,) probe transitions."""
    data = _device(Transition(obs, action, reward, next_obs, terminated))
    buffer = replay_insert(replay_init(example_transition(1, 1), PROBE_ROWS), data)
    _, fns = _agent(PROBE, 1, 1)
    init_key, train_key = jax.random.split(jax.random.PRNGKey(seed))
    state, _ = fns["update_many"](_init(PROBE, init_key, 1, 1), _sample, buffer, train_key, PROBE_UPDATES)
    return fns, state


def _probe_q(fns, state, obs, action):
    column = lambda v: _device(np.reshape(v, (-1, 1)))
    return np.asarray(fns["critic_values"](state.critic_params, column(obs), column(action)))  # (2, N)


def _uniform_columns(seed, count):
    rng = np.random.default_rng(seed)
    return [rng.uniform(-1, 1, (PROBE_ROWS, 1)) for _ in range(count)]


def test_probe_constant_reward():
    obs, action, next_obs = _uniform_columns(0, 3)
    ones = np.ones(PROBE_ROWS)
    fns, state = _train_probe(obs, action, ones, next_obs, ones)
    grid_obs, grid_act = np.meshgrid(np.linspace(-1, 1, 9), np.linspace(-1, 1, 9))
    np.testing.assert_allclose(_probe_q(fns, state, grid_obs, grid_act), 1.0, atol=0.08)


def test_probe_reward_equals_observation():
    obs, action, next_obs = _uniform_columns(1, 3)
    fns, state = _train_probe(obs, action, obs[:, 0], next_obs, np.ones(PROBE_ROWS))
    probe_obs = np.linspace(-0.9, 0.9, 19)
    q = _probe_q(fns, state, probe_obs, np.zeros_like(probe_obs))
    np.testing.assert_allclose(q, np.broadcast_to(probe_obs, q.shape), atol=0.1)


@pytest.mark.parametrize("layer_norm, split", [(True, False), (False, True)], ids=["layer_norm", "split"])
def test_probe_critic_variants_learn_the_reward(layer_norm, split):
    """td3.critic_layer_norm (LayerNorm parameters) and td3.critic_split (a second, state-only MLP) still fit r = obs."""
    config = dataclasses.replace(PROBE, critic_layer_norm=layer_norm, critic_split=split)
    td3 = make_td3(config, 1, 1)
    state = td3.init(jax.random.PRNGKey(0))
    assert ("LayerNorm_0" in state.critic_params["params"]["MLP_0"]) == layer_norm
    assert ("MLP_1" in state.critic_params["params"]) == split
    obs, action, next_obs = _uniform_columns(1, 3)
    data = _device(Transition(obs, action, obs[:, 0], next_obs, np.ones(PROBE_ROWS)))
    buffer = replay_insert(replay_init(example_transition(1, 1), PROBE_ROWS), data)
    update_many = jax.jit(td3.update_many, static_argnames=("sample_fn", "num_updates"))
    state, _ = update_many(state, _sample, buffer, jax.random.PRNGKey(1), PROBE_UPDATES)
    # LayerNorm makes the first layer nearly scale-invariant: with a 2-D input (obs, action = 0) it cannot
    # resolve the magnitude right at the origin, so the probe points skip obs = 0
    probe_obs = np.delete(np.linspace(-0.8, 0.8, 17), 8)[:, None].astype(np.float32)
    q = np.asarray(jax.jit(td3.critic_values)(state.critic_params, probe_obs, np.zeros_like(probe_obs)))
    np.testing.assert_allclose(q, np.broadcast_to(probe_obs[:, 0], q.shape), atol=0.1)


def test_probe_one_step_discounting():
    (action,) = _uniform_columns(2, 1)
    second = (np.arange(PROBE_ROWS) % 2).astype(np.float64)  # 0: obs 0 -> obs 1, r 0; 1: obs 1 terminal, r 1
    fns, state = _train_probe(second[:, None], action, second, np.ones((PROBE_ROWS, 1)), second)
    actions = np.linspace(-1, 1, 5)
    np.testing.assert_allclose(_probe_q(fns, state, np.ones(5), actions), 1.0, atol=0.05)
    np.testing.assert_allclose(_probe_q(fns, state, np.zeros(5), actions), PROBE.gamma, atol=0.05)


def test_probe_actor_finds_best_action():
    """One-step bandit r = -(a - 0.5)^2 at a fixed obs; the actor must move to a = 0.5.

    The observation is held at 0 because the argmax of a flat-topped Q is ill-conditioned: with a
    random observation the critic's small value errors shift its argmax by ~0.1 per obs.
    """
    (action,) = _uniform_columns(3, 1)
    reward = -((action[:, 0] - 0.5) ** 2)
    zeros = np.zeros((PROBE_ROWS, 1))
    fns, state = _train_probe(zeros, action, reward, zeros, np.ones(PROBE_ROWS))
    chosen = np.asarray(fns["act"](state.actor_params, jnp.zeros((1, 1))))
    np.testing.assert_allclose(chosen, 0.5, atol=0.05)


# ----------------------------------------------------------------------------- residual actor on a prior

PRIOR = np.array([[2.0, 0.0], [0.0, -1.5], [0.5, 0.5]], np.float32)  # (OBS, ACT)


def test_fresh_residual_actor_is_its_prior_and_the_prior_never_trains():
    """A new residual actor acts as tanh(obs @ prior); updates change the MLP but not the prior."""
    config = dataclasses.replace(BASE, policy_delay=1)
    td3 = make_td3(config, OBS, ACT, actor_prior=PRIOR)
    state = td3.init(jax.random.PRNGKey(0))
    obs = jnp.asarray(np.random.default_rng(3).normal(size=(64, OBS)), jnp.float32)
    np.testing.assert_allclose(np.asarray(td3.act(state.actor_params, obs)), np.tanh(np.asarray(obs) @ PRIOR),
                               rtol=1e-6, atol=1e-6)
    update = jax.jit(td3.update)
    for step in range(5):
        state, _ = update(state, _random_batch(step, 32), jax.random.PRNGKey(step))
    np.testing.assert_array_equal(np.asarray(state.actor_params["params"]["prior"]), PRIOR)
    assert not np.allclose(np.asarray(td3.act(state.actor_params, obs)), np.tanh(np.asarray(obs) @ PRIOR))


def test_soft_clip_is_the_identity_inside_its_knee_smooth_at_it_and_bounded():
    """soft_clip: x on [-0.9, 0.9], slope 1 at the knee (no kink), monotone, within [-1, 1]; numpy == jax.numpy."""
    from uavjax.deploy.numpy_policy import SOFT_CLIP_KNEE, squash

    x = np.linspace(-6, 6, 2401)
    y = squash(x, "soft_clip")
    inside = np.abs(x) <= SOFT_CLIP_KNEE
    np.testing.assert_array_equal(y[inside], x[inside])
    assert np.all(np.diff(y) >= 0) and np.all(np.abs(y) <= 1.0) and y[-1] > 0.999
    slope = np.gradient(y, x)
    knee = np.argmin(np.abs(x - SOFT_CLIP_KNEE))
    np.testing.assert_allclose(slope[knee - 2:knee + 3], 1.0, atol=0.02)
    np.testing.assert_allclose(np.asarray(squash(jnp.asarray(x, jnp.float32), "soft_clip", jnp)), y, atol=1e-6)
    with pytest.raises(ValueError, match="unknown actor squash 'relu'"):
        squash(x, "relu")


def test_a_fresh_soft_clip_residual_actor_is_the_clipped_pd_ff_below_the_knee():
    """Under soft_clip the prior is the classical PD+FF baseline itself wherever its command is within 0.9."""
    from uavjax.env.observation import OBS_SIZE
    from uavjax.evaluation.baselines import classical_policy
    from uavjax.training.prior import prior_matrix

    gains = np.array([8.0, 1.2, 1.0], np.float32)
    td3 = make_td3(dataclasses.replace(BASE, actor_squash="soft_clip"), OBS_SIZE, 2, actor_prior=prior_matrix(gains))
    state = td3.init(jax.random.PRNGKey(0))
    obs = jnp.asarray(0.05 * np.random.default_rng(6).normal(size=(512, OBS_SIZE)), jnp.float32)
    actor, classical = np.asarray(td3.act(state.actor_params, obs)), np.asarray(classical_policy(gains, obs))
    inside = np.all(np.abs(classical) < 0.9, axis=-1)
    assert 50 < inside.sum() < len(obs)  # both regimes present
    np.testing.assert_allclose(actor[inside], classical[inside], atol=1e-6)
    outside = ~inside
    assert np.all(np.abs(actor[outside] - classical[outside]) <= 0.1 + 1e-6)


def test_actor_start_updates_holds_the_actor_while_the_critic_learns():
    """Before actor_start_updates critic steps the actor is unchanged; after them it moves."""
    config = dataclasses.replace(BASE, policy_delay=1, actor_start_updates=3, prior_weight=0.5)
    td3 = make_td3(config, OBS, ACT, actor_prior=PRIOR)
    state = td3.init(jax.random.PRNGKey(1))
    first = state.actor_params
    update = jax.jit(td3.update)
    for step in range(3):
        state, metrics = update(state, _random_batch(step, 32), jax.random.PRNGKey(step))
        assert np.isfinite(float(metrics["actor_loss"]))
    assert _leaves_equal(state.actor_params, first)
    critic_before = state.critic_params
    state, _ = update(state, _random_batch(9, 32), jax.random.PRNGKey(9))
    assert not _leaves_equal(state.actor_params, first)
    assert not _leaves_equal(state.critic_params, critic_before)


def test_prior_weight_pulls_the_actor_back_to_its_prior():
    """With a large prior_weight, training keeps the actor closer to the prior than without it."""
    obs = jnp.asarray(np.random.default_rng(4).normal(size=(256, OBS)), jnp.float32)
    distances = []
    for weight in (0.0, 50.0):
        config = dataclasses.replace(BASE, policy_delay=1, prior_weight=weight, actor_lr=3e-3)
        td3 = make_td3(config, OBS, ACT, actor_prior=PRIOR)
        state = td3.init(jax.random.PRNGKey(2))
        update = jax.jit(td3.update)
        for step in range(40):
            state, _ = update(state, _random_batch(step, 32), jax.random.PRNGKey(step))
        distances.append(float(np.mean((np.asarray(td3.act(state.actor_params, obs))
                                        - np.tanh(np.asarray(obs) @ PRIOR)) ** 2)))
    assert distances[1] < 0.5 * distances[0], distances


# ----------------------------------------------------------------------------- CAPS smoothness


def test_smoothness_penalties_of_a_linear_actor_match_hand_computation():
    """For pi(s) = s @ W the temporal term is mean |(s - s') @ W|^2, the spatial term ~ std^2 |W|_F^2."""
    weights = jnp.asarray(PRIOR)
    linear = lambda params, obs: obs @ params  # noqa: E731
    rng = np.random.default_rng(5)
    obs, next_obs = (jnp.asarray(rng.normal(size=(4096, OBS)), jnp.float32) for _ in range(2))
    temporal = losses.temporal_smoothness(linear, weights, obs, next_obs)
    spatial = losses.spatial_smoothness(linear, weights, obs, jax.random.PRNGKey(0), 0.1)
    expected_temporal = np.mean(np.sum((np.asarray(obs - next_obs) @ PRIOR) ** 2, axis=-1))
    np.testing.assert_allclose(float(temporal), expected_temporal, rtol=1e-5)
    np.testing.assert_allclose(float(spatial), 0.01 * np.sum(PRIOR ** 2), rtol=0.05)  # sampling error ~2%


def test_temporal_smoothness_makes_the_actor_change_less_between_consecutive_observations():
    """Trained on the same batches, a large temporal weight leaves a smaller |pi(s) - pi(s')| than none."""
    batch = _random_batch(11, 256)
    changes = []
    for weight in (0.0, 30.0):
        config = dataclasses.replace(BASE, policy_delay=1, actor_lr=3e-3, temporal_smoothness_weight=weight)
        td3 = make_td3(config, OBS, ACT)
        state = td3.init(jax.random.PRNGKey(3))
        update = jax.jit(td3.update)
        for step in range(60):
            state, _ = update(state, _random_batch(step, 32), jax.random.PRNGKey(step))
        change = td3.act(state.actor_params, batch.obs) - td3.act(state.actor_params, batch.next_obs)
        changes.append(float(jnp.mean(jnp.sum(jnp.square(change), axis=-1))))
    assert changes[1] < 0.5 * changes[0], changes


@pytest.mark.slow  # ~25k updates of the cpu preset's networks: a minute or more on a 2-core CPU
def test_cpu_preset_critic_converges_within_its_update_budget():
    """Continuing constant reward: Q must reach r / (1 - gamma) within the cpu preset's update budget (5%)."""
    from uavjax.presets import preset

    config = preset("cpu")
    train = config.train
    budget = int(train.total_env_steps / train.num_envs * train.updates_per_step)
    td3 = make_td3(config.td3, 1, 1)
    obs, action, next_obs = _uniform_columns(5, 3)
    rows = PROBE_ROWS
    data = _device(Transition(obs, action, np.ones(rows), next_obs, np.zeros(rows)))
    buffer = replay_insert(replay_init(example_transition(1, 1), rows), data)
    sample = lambda b, k: replay_sample(b, k, config.td3.batch_size)  # noqa: E731
    state = td3.init(jax.random.PRNGKey(0))
    run = jax.jit(td3.update_many, static_argnames=("sample_fn", "num_updates"))
    state, _ = run(state, sample, buffer, jax.random.PRNGKey(1), budget)
    # probed at obs 0.5, not 0: the preset's LayerNorm critic cannot resolve an all-zero input (obs 0, action 0);
    # the env's observations never are (in_view is 1 while the target is seen)
    q = np.asarray(td3.critic_values(state.critic_params, jnp.full((5, 1), 0.5), jnp.linspace(-1, 1, 5)[:, None]))
    expected = 1.0 / (1.0 - config.td3.gamma)
    np.testing.assert_allclose(q, expected, rtol=0.05)


def test_without_actor_learning_the_delayed_step_moves_only_targets_and_average():
    """learn_actor=False (the actor learns from simulator windows): the actor stays, the targets and average follow."""
    config = dataclasses.replace(BASE, policy_delay=1, actor_ema_rate=0.5)
    td3 = make_td3(config, OBS, ACT, learn_actor=False)
    state = td3.init(jax.random.PRNGKey(2))
    moved = state.replace(actor_params=jax.tree.map(lambda x: x + 1.0, state.actor_params))
    after, metrics = jax.jit(td3.update)(moved, _random_batch(3, 32), jax.random.PRNGKey(3))
    assert np.isfinite(float(metrics["actor_loss"]))
    assert _leaves_equal(after.actor_params, moved.actor_params)
    assert _leaves_equal(after.actor_opt_state, moved.actor_opt_state)
    np.testing.assert_allclose(after.target_actor_params["params"]["MLP_0"]["Dense_0"]["bias"],
                               state.target_actor_params["params"]["MLP_0"]["Dense_0"]["bias"] + config.tau, rtol=1e-5)
    assert not _leaves_equal(after.averaged_actor_params, state.averaged_actor_params)
