"""Device-resident circular replay buffer as pure functions over an explicit pytree.

The buffer holds any pytree of transitions; every leaf has a leading axis of length `capacity`.
Insertion is a modular scatter (no rolling of the arrays), so an insert costs O(n) regardless of
capacity and the whole buffer can live inside jit / scan.
"""

from __future__ import annotations

import functools
from typing import Any, Callable

import flax
import jax
import jax.numpy as jnp


@flax.struct.dataclass
class ReplayBuffer:
    """Circular storage: `data` leaves are (capacity, ...); `insert_index`, `size` are int32 scalars."""

    data: Any  # pytree, every leaf (capacity, ...)
    insert_index: jax.Array  # int32 (), next slot to write
    size: jax.Array  # int32 (), number of filled slots, <= capacity

    @property
    def capacity(self) -> int:
        """Static number of slots (the leading length of the data leaves)."""
        return jax.tree.leaves(self.data)[0].shape[0]


def replay_init(example_item: Any, capacity: int) -> ReplayBuffer:
    """Empty buffer of `capacity` zero slots shaped and typed like one unbatched `example_item`."""
    if capacity <= 0:
        raise ValueError(f"replay capacity must be positive, got {capacity}")
    data = jax.tree.map(
        lambda x: jnp.zeros((capacity,) + jnp.shape(x), jnp.asarray(x).dtype), example_item
    )
    return ReplayBuffer(data=data, insert_index=jnp.int32(0), size=jnp.int32(0))


def _batch_length(buffer: ReplayBuffer, items: Any) -> int:
    """Static leading length n of `items`, checked against the buffer's slot shapes."""
    data_leaves, data_tree = jax.tree.flatten(buffer.data)
    item_leaves, item_tree = jax.tree.flatten(items)
    if data_tree != item_tree:
        raise ValueError(f"replay items structure {item_tree} does not match buffer {data_tree}")
    lengths = {leaf.shape[0] for leaf in item_leaves}
    if len(lengths) != 1:
        raise ValueError(f"replay items have different leading lengths {sorted(lengths)}")
    for slot, item in zip(data_leaves, item_leaves):
        if slot.shape[1:] != item.shape[1:]:
            raise ValueError(f"replay item shape {item.shape[1:]} does not match slot {slot.shape[1:]}")
    (n,) = lengths
    if n > buffer.capacity:
        raise ValueError(f"cannot insert {n} items into a replay buffer of capacity {buffer.capacity}")
    return n


def replay_insert(buffer: ReplayBuffer, items: Any) -> ReplayBuffer:
    """Writes a batch (leaves (n, ...), n static <= capacity) at consecutive slots modulo capacity."""
    n = _batch_length(buffer, items)
    capacity = buffer.capacity
    slots = (buffer.insert_index + jnp.arange(n, dtype=jnp.int32)) % capacity  # (n,), distinct
    data = jax.tree.map(
        lambda store, x: store.at[slots].set(jnp.asarray(x, store.dtype), unique_indices=True),
        buffer.data,
        items,
    )
    return ReplayBuffer(
        data=data,
        insert_index=((buffer.insert_index + n) % capacity).astype(jnp.int32),
        size=jnp.minimum(buffer.size + n, capacity).astype(jnp.int32),
    )


def replay_sample(buffer: ReplayBuffer, key: jax.Array, batch_size: int) -> Any:
    """Uniform sample with replacement of `batch_size` filled slots (leaves (batch_size, ...)).

    On an empty buffer it returns copies of slot 0 (zeros); callers should sample only once
    something was inserted.
    """
    slots = jax.random.randint(key, (batch_size,), 0, jnp.maximum(buffer.size, 1))  # (batch,)
    return jax.tree.map(lambda store: store[slots], buffer.data)


@functools.lru_cache(maxsize=None)
def replay_sampler(batch_size: int) -> Callable[[ReplayBuffer, jax.Array], Any]:
    """`(buffer, key) -> batch` sampler; the same object for equal batch_size (a stable jit static arg)."""

    def sample(buffer: ReplayBuffer, key: jax.Array) -> Any:
        return replay_sample(buffer, key, batch_size)

    return sample
