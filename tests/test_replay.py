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


def test_prioritized_sampling_by_hand():
    """Slots 0 and 1 filled, priorities 1 and 3 (slot 2 empty, priority 5 ignored): at alpha 1,
    P = (1/4, 3/4). Four stratified draws fall one in each quarter of the mass [0, 4): the
    first in slot 0's [0, 1), the other three in slot 1's [1, 4), whatever the key."""
    buf = replay.init({"x": jnp.float32(0), "a": jnp.int32(0)}, capacity=3)
    buf = replay.add(buf, _items(0, 2))
    p = jnp.array([1.0, 3.0, 5.0])
    for seed in range(3):
        idx, prob = replay.sample_prioritized(buf, p, jax.random.key(seed), 4, 1.0)
        np.testing.assert_array_equal(idx, [0, 1, 1, 1])
        np.testing.assert_allclose(prob, [0.25, 0.75, 0.75, 0.75], rtol=1e-6)
    # alpha 0: every filled slot equally likely, whatever its priority.
    _, prob = replay.sample_prioritized(buf, p, jax.random.key(0), 4, 0.0)
    np.testing.assert_allclose(prob, 0.5, rtol=1e-6)


def test_prioritized_sampling_frequencies_follow_the_priorities():
    buf = replay.init({"x": jnp.float32(0), "a": jnp.int32(0)}, capacity=8)
    buf = replay.add(buf, _items(0, 5))  # slots 0..4 filled
    p = jnp.array([4.0, 0.0, 1.0, 9.0, 2.0, 7.0, 7.0, 7.0])  # slots 5..7 are empty
    idx, _ = jax.jit(lambda k: replay.sample_prioritized(buf, p, k, 20_000, 0.5))(
        jax.random.key(3))
    freq = np.bincount(np.asarray(idx), minlength=8) / 20_000
    mass = np.sqrt([4.0, 0.0, 1.0, 9.0, 2.0, 0, 0, 0])
    np.testing.assert_allclose(freq, mass / mass.sum(), atol=0.005)
    assert freq[1] == 0 and freq[5:].sum() == 0  # priority 0 and empty slots are never drawn


def test_prioritized_batch_weights_by_hand():
    """N = 2 filled slots at P = (1/4, 3/4): (N P)^-beta at beta 1 is 2 and 2/3, scaled by the
    batch's largest to 1 and 1/3; at beta 0 every weight is 1."""
    from jaxrl.agents.common import prioritized_batch

    buf = replay.init(replay.transition_item(jnp.zeros(2), jnp.int32(0)), capacity=3)
    items = {"obs": jnp.array([[0.0, 1.0], [2.0, 3.0]]), "action": jnp.array([0, 1]),
             "reward": jnp.array([1.0, 2.0]), "terminated": jnp.array([0.0, 1.0]),
             "next_obs": jnp.zeros((2, 2))}
    buf = replay.add(buf, items)
    p = jnp.array([1.0, 3.0, 0.0])
    b = prioritized_batch(buf, p, jax.random.key(0), 4, 0.9, 1.0, 1.0)
    np.testing.assert_array_equal(b["idx"], [0, 1, 1, 1])
    np.testing.assert_allclose(b["weight"], [1.0, 1 / 3, 1 / 3, 1 / 3], rtol=1e-5)
    np.testing.assert_allclose(b["reward"], [1.0, 2.0, 2.0, 2.0])
    np.testing.assert_allclose(b["discount"], [0.9, 0.0, 0.0, 0.0])
    b0 = prioritized_batch(buf, p, jax.random.key(0), 4, 0.9, 1.0, 0.0)
    np.testing.assert_allclose(b0["weight"], 1.0)
