"""The circular replay buffer: wrap-around, sampling only filled slots, runs of one env's
consecutive transitions, vmapping over seeds."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrl import replay


def _items(start, n):
    return {"x": jnp.arange(start, start + n, dtype=jnp.float32), "a": jnp.arange(n) % 2}


def test_add_wraps_around_and_overwrites_the_oldest():
    buf = replay.init({"x": jnp.float32(0), "a": jnp.int32(0)}, capacity=5)
    buf = replay.add(buf, _items(0, 3))  # slots 0..2
    assert int(buf.size) == 3 and int(buf.pos) == 3
    buf = replay.add(buf, _items(3, 4))  # 3, 4 -> slots 3, 4; 5, 6 -> slots 0, 1
    assert int(buf.size) == 5 and int(buf.pos) == 2
    np.testing.assert_array_equal(buf.data["x"], [5, 6, 2, 3, 4])


def test_sampling_draws_only_filled_slots():
    buf = replay.init({"x": jnp.float32(0), "a": jnp.int32(0)}, capacity=100)
    buf = replay.add(buf, _items(1, 7))  # values 1..7 in slots 0..6; the rest are zeros
    s = replay.sample(buf, jax.random.key(0), 5000)
    values = np.asarray(s["x"])
    assert values.min() >= 1 and values.max() <= 7
    assert set(np.unique(values)) == set(range(1, 8))  # all filled slots are reachable


def test_sampling_after_wrap_reaches_every_slot():
    buf = replay.init({"x": jnp.float32(0), "a": jnp.int32(0)}, capacity=4)
    buf = replay.add(buf, _items(10, 3))
    buf = replay.add(buf, _items(13, 3))
    s = replay.sample(buf, jax.random.key(1), 4000)
    assert set(np.unique(np.asarray(s["x"]))) == {12.0, 13.0, 14.0, 15.0}


def test_buffer_vmaps_over_seeds():
    bufs = jax.vmap(lambda _: replay.init({"x": jnp.float32(0)}, 8))(jnp.arange(3))
    items = {"x": jnp.arange(6, dtype=jnp.float32).reshape(3, 2)}
    bufs = jax.vmap(replay.add)(bufs, items)
    np.testing.assert_array_equal(bufs.size, [2, 2, 2])
    np.testing.assert_array_equal(bufs.data["x"][:, :2], [[0, 1], [2, 3], [4, 5]])


def test_sequences_follow_one_env_and_never_read_past_the_newest():
    # 2 envs, capacity 6: four adds of (10 s + env) at steps s = 0..3 wrap around, so the buffer
    # holds steps 1-3; runs of 2 can start at steps 1 and 2 only.
    buf = replay.init({"x": jnp.float32(0)}, capacity=6)
    for step in range(4):
        buf = replay.add(buf, {"x": 10.0 * step + jnp.arange(2, dtype=jnp.float32)})
    idx = replay.sequence_indices(buf, jax.random.key(0), 2000, 2, 2)
    seq = np.asarray(buf.data["x"][idx])
    assert seq.shape == (2000, 2)
    assert {tuple(r) for r in seq.tolist()} == {(10, 20), (11, 21), (20, 30), (21, 31)}
    with pytest.raises(ValueError, match="multiple of the stride"):
        replay.sequence_indices(replay.init({"x": jnp.float32(0)}, 5), jax.random.key(0), 4, 2, 2)
