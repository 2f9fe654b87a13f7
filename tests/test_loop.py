"""The training loop: one compile for many seeds, reproducibility, metric reduction, chunking."""

import jax
import jax.numpy as jnp
import numpy as np

import envs
from jaxrl import loop
from jaxrl.agents import a2c, reinforce
from jaxrl.rollout import Transition


def _trainer(num_seeds, updates_per_chunk=5):
    env, params = envs.make("CartPole-v1")
    algo = a2c.make(env, params, a2c.A2CConfig(num_envs=4, rollout_len=8))
    return loop.make_train(algo, num_seeds, updates_per_chunk)


def test_eight_seeds_train_in_one_compiled_program():
    trainer = _trainer(8)
    states = trainer.init(jax.random.key(0))
    states, history = loop.run(trainer, states, num_chunks=3)
    assert trainer.traces == 1  # one trace -> one compile for all 8 seeds and all chunks
    assert history[-1].metrics["loss"].shape == (8,)
    # The seeds are different runs: their parameters differ.
    w = jax.tree.leaves(states.params)[0]
    assert not np.allclose(w[0], w[1])


def test_same_seed_gives_identical_parameters():
    finals = []
    for _ in range(2):
        trainer = _trainer(2)
        states, _ = loop.run(trainer, trainer.init(jax.random.key(42)), num_chunks=2)
        finals.append(jax.tree.map(np.asarray, states.params))
    for a, b in zip(jax.tree.leaves(finals[0]), jax.tree.leaves(finals[1]), strict=True):
        np.testing.assert_array_equal(a, b)


def test_vmapped_seed_equals_a_single_run():
    """Seed i of a batched run is the same computation as that seed trained alone."""
    many = _trainer(3)
    states_many, _ = loop.run(many, many.init(jax.random.key(7)), num_chunks=2)
    one = _trainer(1)
    key = jax.random.key(7)
    from jaxrl.agents.common import hyperparams

    hp = {k: jnp.full((1,), v) for k, v in hyperparams(one.algo.config).items()}
    s1 = one.init_batch(jax.vmap(lambda i: jax.random.fold_in(key, i))(jnp.array([2])), hp)
    s1, _ = loop.run(one, s1, num_chunks=2)
    for a, b in zip(jax.tree.leaves(states_many.params), jax.tree.leaves(s1.params), strict=True):
        np.testing.assert_allclose(a[2], b[0], rtol=1e-5, atol=1e-6)


def test_metrics_are_reduced_per_chunk():
    stacked = {
        "loss": jnp.array([1.0, 3.0]),
        "episodes": jnp.array([2.0, 1.0]),
        "return_sum": jnp.array([10.0, 20.0]),
        "length_sum": jnp.array([4.0, 6.0]),
        "staleness_max": jnp.array([1.0, 5.0]),
    }
    m = loop.finish_metrics(jax.device_get(loop.reduce_metrics(stacked)))
    assert float(m["loss"]) == 2.0
    assert float(m["episodes"]) == 3.0
    assert float(m["episode_return"]) == 10.0  # 30 / 3 episodes
    assert float(m["staleness_max"]) == 5.0


def test_plan_chunks_covers_the_budget_in_equal_chunks():
    per_chunk, chunks = loop.plan_chunks(steps_per_update=128, total_steps=100_000, updates_per_chunk=50)
    assert per_chunk * chunks * 128 >= 100_000
    assert (per_chunk * chunks - 1) * 128 < 100_000 + per_chunk * 128
    assert loop.plan_chunks(128, 10, 50) == (1, 1)


def test_reinforce_returns_are_complete_only_inside_finished_episodes():
    # One env, 5 steps, an episode ends at step 2 (terminated); steps 3-4 belong to an
    # unfinished episode and are masked out.
    done = jnp.array([[0], [0], [1], [0], [0]], bool)
    traj = Transition(
        obs=jnp.zeros((5, 1, 1)), action=jnp.zeros((5, 1), jnp.int32),
        reward=jnp.ones((5, 1)), terminated=done, truncated=jnp.zeros((5, 1), bool),
        next_obs=jnp.zeros((5, 1, 1)), log_prob=jnp.zeros((5, 1)), episode_done=done,
        episode_return=jnp.zeros((5, 1)), episode_length=jnp.zeros((5, 1), jnp.int32),
    )
    returns, complete = reinforce.monte_carlo_returns(traj, 0.5)
    np.testing.assert_allclose(returns[:3, 0], [1 + 0.5 + 0.25, 1.5, 1.0])
    np.testing.assert_array_equal(complete[:, 0], [True, True, True, False, False])
