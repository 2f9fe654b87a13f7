"""Running observation normalisation: the statistics equal the batch statistics of everything
seen, gradients never move them, PPO with it (and a reward scale) trains and checkpoints, and
DDPG keeps them in its state and acts on the standardised observation."""

import jax
import jax.numpy as jnp
import numpy as np

import envs
from jaxrl.agents.common import ActorCritic
from jaxrl.rollout import VecEnv


def _ac():
    env, params = envs.make("Pendulum-v1")
    return ActorCritic(VecEnv(env, params, 2), (8,), "tanh", normalize_obs=True)


def test_running_statistics_equal_those_of_all_batches_together():
    ac = _ac()
    params = ac.init(jax.random.key(0))
    rng = np.random.default_rng(0)
    batches = [rng.normal(3.0, 2.0, (n, 3)).astype(np.float32) for n in (5, 17, 64)]
    for b in batches:
        params = ac.update_obs_norm(params, jnp.asarray(b))
    everything = np.concatenate(batches)
    stats = params["obs_norm"]
    # The prior (count 1e-4 at mean 0, var 1) weighs 1e-4 / 86 of the result.
    np.testing.assert_allclose(stats["mean"], everything.mean(0), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(stats["var"], everything.var(0), rtol=1e-4)
    np.testing.assert_allclose(stats["count"], 86 + 1e-4, rtol=1e-6)
    normed = ac._obs(params, jnp.asarray(everything))
    np.testing.assert_allclose(np.asarray(normed).mean(0), 0.0, atol=1e-4)
    np.testing.assert_allclose(np.asarray(normed).std(0), 1.0, atol=1e-4)


def test_gradients_do_not_reach_the_statistics():
    ac = _ac()
    params = ac.update_obs_norm(ac.init(jax.random.key(1)), jnp.ones((4, 3)) * 2.0)
    grads = jax.grad(lambda p: ac.values(p, jnp.ones((4, 3))).sum()
                     + ac.dist(p, jnp.ones((4, 3))).log_prob(jnp.zeros((4, 1))).sum())(params)
    assert all(float(jnp.abs(g).max()) == 0.0 for g in jax.tree.leaves(grads["obs_norm"]))
    assert max(float(jnp.abs(g).max()) for g in jax.tree.leaves(grads["value"])) > 0


def test_ppo_with_normalised_observations_and_a_reward_scale_trains_and_evaluates(tmp_path):
    from jaxrl.flags import parse_args
    from jaxrl.run import train

    run, cfg, _ = parse_args(["--algo", "ppo", "--env", "Pendulum-v1", "--num-seeds", "2",
                              "--total-steps", "8192", "--normalize-obs", "--reward-scale",
                              "0.1", "--eval-episodes", "2", "--num-envs", "8",
                              "--rollout-len", "64"])
    summary = train(run, cfg, quiet=True, out_dir=str(tmp_path))
    stats = jax.tree.map(np.asarray, summary["states"].params["obs_norm"])
    assert np.all(stats["count"] > 8192 - 1)  # every observation of both seeds' rollouts
    assert np.all(np.abs(stats["mean"][:, :2]) <= 1.0) and np.all(stats["var"] > 0)
    assert np.all(np.isfinite(summary["eval_return_per_seed"]))


def test_ddpg_folds_every_observation_and_acts_on_the_standardised_one():
    # TD3 is DDPG's `make` with other defaults: the same code path.
    from jaxrl.agents.common import obs_norm_apply
    from jaxrl.networks import DeterministicActor
    from jaxrl.flags import parse_args
    from jaxrl.run import setup, train

    run, cfg, _ = parse_args(["--algo", "ddpg", "--env", "Pendulum-v1", "--num-seeds", "2",
                              "--total-steps", "1000", "--num-envs", "4", "--learning-starts",
                              "400", "--batch-size", "32", "--hidden", "16,16",
                              "--normalize-obs", "--eval-episodes", "2"])
    summary = train(run, cfg, quiet=True)
    states = summary["states"]
    stats = jax.tree.map(np.asarray, states.obs_norm)
    steps = summary["env_steps_per_seed"]  # 1000 rounded up to whole chunks
    assert steps >= 1000
    np.testing.assert_allclose(stats["count"], steps + 1e-4, rtol=1e-6)
    # Pendulum's observation is (cos, sin, angular velocity): the first two lie in [-1, 1].
    assert np.all(np.abs(stats["mean"][:, :2]) <= 1.0) and np.all(stats["var"] > 0)
    assert np.all(np.isfinite(summary["eval_return_per_seed"]))
    # The policy params carry the statistics: the greedy action is the actor's on the
    # standardised observation.
    algo = setup(run, cfg).algo
    one = jax.tree.map(lambda x: x[0], states)
    obs = jnp.array([0.5, -0.8, 3.0])
    actor = DeterministicActor(1, (-2.0,), (2.0,), (16, 16), "relu")
    expected = actor.apply(one.actor, obs_norm_apply(one.obs_norm, obs))
    got = algo.act(algo.policy_params(one), obs, jax.random.key(0), greedy=True)
    np.testing.assert_allclose(got, expected, rtol=1e-6)
    assert not np.allclose(got, actor.apply(one.actor, obs))  # the raw observation acts otherwise
