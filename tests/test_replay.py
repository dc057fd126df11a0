"""Replay buffer: modular insertion, size cap, sampling only filled slots, jit."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uavjax.training.replay import ReplayBuffer, replay_init, replay_insert, replay_sample, replay_sampler


# jitted once per shape: eager dispatch compiles every small op separately, which is slow on CPU
insert = jax.jit(replay_insert)
sample = jax.jit(replay_sample, static_argnums=2)


def _example():
    return {"x": jnp.zeros((2,), jnp.float32), "i": jnp.zeros((), jnp.int32)}


def _items(values):
    values = np.asarray(values)
    return {"x": jnp.stack([values, -values], axis=1).astype(jnp.float32), "i": jnp.asarray(values, jnp.int32)}


def test_init_shapes_and_capacity():
    buffer = replay_init(_example(), 7)
    assert buffer.capacity == 7
    assert buffer.data["x"].shape == (7, 2) and buffer.data["x"].dtype == jnp.float32
    assert buffer.data["i"].shape == (7,) and buffer.data["i"].dtype == jnp.int32
    assert int(buffer.size) == 0 and int(buffer.insert_index) == 0
    assert buffer.size.dtype == jnp.int32 and buffer.insert_index.dtype == jnp.int32


def test_insert_wraps_around_modularly():
    buffer = replay_init(_example(), 5)
    buffer = insert(buffer, _items([1, 2, 3]))
    np.testing.assert_array_equal(buffer.data["i"], [1, 2, 3, 0, 0])
    assert int(buffer.insert_index) == 3 and int(buffer.size) == 3
    buffer = insert(buffer, _items([4, 5, 6, 7]))  # slots 3, 4, 0, 1
    np.testing.assert_array_equal(buffer.data["i"], [6, 7, 3, 4, 5])
    np.testing.assert_array_equal(buffer.data["x"][:, 0], [6, 7, 3, 4, 5])
    np.testing.assert_array_equal(buffer.data["x"][:, 1], [-6, -7, -3, -4, -5])
    assert int(buffer.insert_index) == 2 and int(buffer.size) == 5
    buffer = insert(buffer, _items([10, 11, 12, 13, 14]))  # a full lap from slot 2
    np.testing.assert_array_equal(buffer.data["i"], [13, 14, 10, 11, 12])
    assert int(buffer.insert_index) == 2 and int(buffer.size) == 5


def test_size_caps_at_capacity():
    buffer = replay_init(_example(), 4)
    sizes = []
    for start in range(0, 9, 3):
        buffer = insert(buffer, _items(np.arange(start, start + 3)))
        sizes.append(int(buffer.size))
    assert sizes == [3, 4, 4]
    np.testing.assert_array_equal(buffer.data["i"], [8, 5, 6, 7])


def test_sample_only_filled_slots():
    buffer = replay_init(_example(), 100)
    buffer = insert(buffer, _items([11, 22, 33]))
    batch = sample(buffer, jax.random.PRNGKey(0), 2000)
    assert batch["i"].shape == (2000,) and batch["x"].shape == (2000, 2)
    assert set(np.asarray(batch["i"]).tolist()) == {11, 22, 33}
    np.testing.assert_array_equal(batch["x"][:, 0], batch["i"])  # rows stay aligned


def test_sample_is_roughly_uniform_over_filled_slots():
    buffer = insert(replay_init(_example(), 50), _items(np.arange(10)))
    batch = sample(buffer, jax.random.PRNGKey(1), 20000)
    counts = np.bincount(np.asarray(batch["i"]), minlength=10)
    assert counts.shape == (10,)
    np.testing.assert_allclose(counts / 20000, 0.1, atol=0.015)


def test_jit_insert_and_sample_match_eager_and_compile_once():
    traces = []

    def step(buffer, items, key):
        traces.append(1)
        buffer = replay_insert(buffer, items)
        return buffer, replay_sample(buffer, key, 8)

    jitted = jax.jit(step)
    buffer = replay_init(_example(), 6)
    eager_buffer = buffer
    for start in (0, 4, 8):
        key = jax.random.PRNGKey(start)
        items = _items(np.arange(start, start + 4))
        buffer, batch = jitted(buffer, items, key)
        eager_buffer, eager_batch = step(eager_buffer, items, key)
        np.testing.assert_array_equal(batch["i"], eager_batch["i"])
    assert isinstance(buffer, ReplayBuffer)
    np.testing.assert_array_equal(buffer.data["i"], eager_buffer.data["i"])
    np.testing.assert_array_equal(buffer.data["i"], [6, 7, 8, 9, 10, 11])
    assert int(buffer.insert_index) == 0 and int(buffer.size) == 6
    assert len(traces) == 1 + 3  # one jit trace, three eager calls


def test_insert_inside_scan():
    def body(buffer, values):
        return replay_insert(buffer, {"x": jnp.stack([values, -values], 1), "i": values.astype(jnp.int32)}), None

    chunks = jnp.arange(12, dtype=jnp.float32).reshape(4, 3)  # 4 inserts of 3
    buffer, _ = jax.lax.scan(body, replay_init(_example(), 5), chunks)
    np.testing.assert_array_equal(buffer.data["i"], [10, 11, 7, 8, 9])
    assert int(buffer.insert_index) == 2 and int(buffer.size) == 5


def test_insert_rejects_bad_batches():
    buffer = replay_init(_example(), 3)
    with pytest.raises(ValueError, match="capacity"):
        replay_insert(buffer, _items([1, 2, 3, 4]))
    with pytest.raises(ValueError, match="shape"):
        replay_insert(buffer, {"x": jnp.zeros((2, 3)), "i": jnp.zeros((2,), jnp.int32)})
    with pytest.raises(ValueError, match="structure"):
        replay_insert(buffer, {"x": jnp.zeros((2, 2))})


def test_replay_sampler_is_stable_and_samples():
    assert replay_sampler(4) is replay_sampler(4) and replay_sampler(4) is not replay_sampler(5)
    buffer = insert(replay_init(_example(), 10), _items([5, 6]))
    batch = jax.jit(replay_sampler(64))(buffer, jax.random.PRNGKey(0))
    assert batch["i"].shape == (64,) and set(np.asarray(batch["i"]).tolist()) == {5, 6}
