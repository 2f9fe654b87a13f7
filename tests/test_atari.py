"""Atari through ale-py's XLA interface: the preprocessing the issue specifies (shapes, dtypes,
life-loss terminals, episodes scored to game over, raw vs clipped reward, the masked reset
step), the masked TD loss, and a DQN smoke run through the CLI."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("ale_py")
pytest.importorskip("chex")

from envs import atari  # noqa: E402


def _random_play(env, steps, seed=0):
    """Random actions inside one jitted scan: every step's outputs, host side."""

    def run(key):
        obs, state = env.reset(key)

        def body(state, k):
            obs, state, reward, term, trunc, info = env.step(k, state, env.sample_actions(k))
            out = {"reward": reward, "term": term, "trunc": trunc, "obs_sum": obs.sum((1, 2, 3)),
                   **{k: info[k] for k in ("valid", "episode_done", "episode_return",
                                            "episode_length", "lives", "raw_reward")}}
            return state, out

        return obs, jax.lax.scan(body, state, jax.random.split(key, steps))[1]

    obs, out = jax.jit(run)(jax.random.key(seed))
    return np.asarray(obs), jax.tree.map(np.asarray, out)


@pytest.fixture(scope="module")
def breakout():
    env = atari.AtariVecEnv("ALE/Breakout-v5", num_envs=4, num_threads=2)
    obs, out = _random_play(env, 700)
    env.close()
    return env, obs, out


def test_ids_and_options():
    assert atari.is_atari("ALE/Pong-v5") and not atari.is_atari("CartPole-v1")
    assert atari.game_name("ALE/SpaceInvaders-v5") == "space_invaders"
    assert atari.game_name("BreakoutNoFrameskip-v4") == "breakout"
    with pytest.raises(ValueError, match="unknown param 'frameskip'.*valid params: sticky"):
        atari.make("ALE/Pong-v5", 2, frameskip=3)
    with pytest.raises(ValueError, match="cannot make Atari game 'no_such_game'"):
        atari.AtariVecEnv("ALE/NoSuchGame-v5", 2)
    with pytest.raises(ValueError, match="sticky must be in"):
        atari.AtariVecEnv("ALE/Pong-v5", 2, sticky=1.5)


def test_observations_are_channel_first_uint8_frame_stacks(breakout):
    env, obs, out = breakout
    assert obs.shape == (4, 4, 84, 84) and obs.dtype == np.uint8
    assert env.obs_shape == (4, 84, 84) and env.action_dim == 4  # Breakout's minimal action set
    assert env.observation_space.dtype == jnp.uint8


def test_life_loss_terminates_learning_but_the_game_goes_on_to_game_over(breakout):
    _, _, out = breakout
    term, lives, done, valid = out["term"], out["lives"], out["episode_done"], out["valid"]
    assert done.sum() >= 2, "700 random steps of 4 Breakout games end some games"
    life_losses = term & ~done
    assert life_losses.sum() >= 4 * done.sum() - 4  # 5 lives: 4 lost lives before each game over
    # A lost life (lives > 0 left) is not the end of the game: the next step is a game step.
    t, e = np.nonzero(life_losses[:-1])
    assert np.all(lives[t, e] > 0) and np.all(valid[t + 1, e])
    # Game over: no lives left, and the next step is ale-py's reset step, masked out.
    t, e = np.nonzero(done[:-1])
    assert np.all(lives[t, e] == 0) and np.all(term[t, e])
    assert not valid[t + 1, e].any()
    assert np.all(out["reward"][t + 1, e] == 0) and not out["term"][t + 1, e].any()
    assert np.all(lives[t + 1, e] == 5)  # a fresh game
    # Every other step is a game step.
    assert valid.sum() == valid.size - done[:-1].sum()


def test_episodes_are_scored_to_game_over_on_the_raw_reward(breakout):
    _, _, out = breakout
    done, valid = out["episode_done"], out["valid"]
    for e in range(4):
        ends = np.nonzero(done[:, e])[0]
        starts = np.concatenate([[0], ends[:-1] + 2])  # after the masked reset step
        for s, t in zip(starts, ends):
            assert out["episode_return"][t, e] == out["raw_reward"][s:t + 1, e].sum()
            assert out["episode_length"][t, e] == valid[s:t + 1, e].sum() == t + 1 - s


def test_learning_reward_is_clipped_and_the_score_is_not():
    env = atari.AtariVecEnv("ALE/SpaceInvaders-v5", num_envs=2, num_threads=2)
    _, out = _random_play(env, 300)
    env.close()
    assert out["raw_reward"].max() >= 5  # Space Invaders pays 5..30 a kill
    assert set(np.unique(out["reward"])) <= {0.0, 1.0}
    np.testing.assert_array_equal(out["reward"], np.sign(out["raw_reward"]))


def test_without_life_loss_terminals_only_game_over_terminates():
    env = atari.AtariVecEnv("ALE/Breakout-v5", num_envs=2, num_threads=2,
                            terminal_on_life_loss=False)
    _, out = _random_play(env, 600)
    env.close()
    assert out["episode_done"].sum() >= 1
    np.testing.assert_array_equal(out["term"], out["episode_done"])


def test_same_seed_same_games():
    env = atari.AtariVecEnv("ALE/Breakout-v5", num_envs=3, num_threads=2)
    _, a = _random_play(env, 150, seed=3)
    _, b = _random_play(env, 150, seed=3)
    env.close()
    np.testing.assert_array_equal(a["obs_sum"], b["obs_sum"])
    np.testing.assert_array_equal(a["raw_reward"], b["raw_reward"])


def test_masked_td_loss_ignores_reset_steps():
    from jaxrl.agents.dqn import dqn_loss
    from jaxrl.networks import QNet

    net = QNet(2, (4,))
    obs = jnp.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    params = net.init(jax.random.key(0), obs[0])
    batch = {"obs": obs, "action": jnp.array([0, 1, 0]), "reward": jnp.array([1.0, 0.0, 5.0]),
             "terminated": jnp.array([1.0, 1.0, 1.0]), "discount": jnp.zeros(3), "next_obs": obs}
    q = net.apply(params, obs)
    # Terminal targets are the rewards: errors r - Q(s, a); MSE is half the squared error.
    err = np.array([1.0 - q[0, 0], 0.0 - q[1, 1], 5.0 - q[2, 0]])
    masked = {**batch, "mask": jnp.array([1.0, 1.0, 0.0])}
    loss, _ = dqn_loss(net, params, params, masked, False, "mse")
    np.testing.assert_allclose(loss, 0.5 * (err[0] ** 2 + err[1] ** 2) / 2, rtol=1e-5)
    loss, _ = dqn_loss(net, params, params, batch, False, "mse")
    np.testing.assert_allclose(loss, 0.5 * np.mean(err ** 2), rtol=1e-5)


def test_dqn_smoke_run_through_the_cli_stopped_by_time_and_resumed(tmp_path):
    """A run cut short by --time-limit (after its first chunk: compiling alone takes longer),
    then resumed: the learner and its buffer come back, the games restart fresh."""
    from jaxrl.train import main

    out = tmp_path / "run"
    rc = main(["--algo", "dqn", "--env", "ALE/Breakout-v5", "--total-steps", "1200",
               "--num-envs", "8", "--buffer-size", "600", "--batch-size", "4",
               "--learning-starts", "600", "--eval-episodes", "2", "--chunk-updates", "50",
               "--checkpoint-every", "0", "--time-limit", "0.01",
               "--env-param", "max_episode_frames=2000", "--out", str(out), "--quiet"])
    assert rc == 0
    first = json.loads((out / "summary.json").read_text())
    assert first["stopped_by_time_limit"] and first["env_steps_per_seed"] == 400
    assert main(["--resume", str(out), "--time-limit", "0", "--quiet"]) == 0  # no limit now
    summary = json.loads((out / "summary.json").read_text())
    assert summary["resumed_at_chunk"] == 1 and not summary["stopped_by_time_limit"]
    assert summary["steps_per_second"] > 0 and summary["eval_epsilon"] == 0.05
    assert summary["compiles"] == 1 and summary["env_steps_per_seed"] == 1200
    assert len(summary["eval_return_per_seed"]) == 1 and summary["eval_return_mean"] >= 0
    metrics = (out / "metrics.csv").read_text().splitlines()
    assert len(metrics) == 1 + 3  # header + 3 chunks of 50 updates x 8 envs
    assert (out / "learning_curve.png").stat().st_size > 0


@pytest.mark.parametrize("algo", ["a2c", "reinforce"])
def test_on_policy_agents_run_on_atari_with_the_cnn_and_the_reset_step_masked(algo, tmp_path):
    from jaxrl.train import main
    from jaxrl.flags import parse_args
    from jaxrl.run import setup

    flags = ["--algo", algo, "--env", "ALE/Pong-v5", "--total-steps", "256", "--num-envs", "4",
             "--rollout-len", "16", "--eval-episodes", "1", "--chunk-updates", "4",
             "--env-param", "max_episode_frames=400"]
    run, cfg, _ = parse_args(flags)
    s = setup(run, cfg)
    params = s.trainer.init(jax.random.key(0)).params
    assert "Conv_0" in params["policy"]["params"]["NatureCNN_0"]  # the Nature CNN, not an MLP
    s.env.close()
    assert main([*flags, "--out", str(tmp_path / "run"), "--quiet"]) == 0
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["compiles"] == 1 and np.isfinite(summary["eval_return_mean"])


def test_masked_actor_critic_loss_ignores_masked_steps():
    """The A2C loss with a mask equals the loss of the unmasked steps alone."""
    from jaxrl.agents.a2c import actor_critic_loss
    from jaxrl.agents.common import ActorCritic
    from jaxrl.rollout import Transition

    class Spec:  # what ActorCritic reads of a vec env
        action_dim, discrete, obs_shape = 3, True, (2,)

    ac = ActorCritic(Spec(), (8,), "tanh")
    params = ac.init(jax.random.key(0))
    k = jax.random.split(jax.random.key(1), 4)
    obs = jax.random.normal(k[0], (4, 2, 2))
    action = jax.random.randint(k[1], (4, 2), 0, 3)
    adv, targets = jax.random.normal(k[2], (4, 2)), jax.random.normal(k[3], (4, 2))
    mask = jnp.array([[1, 1], [1, 0], [1, 1], [0, 1]], bool)
    z = jnp.zeros((4, 2))
    traj = Transition(obs, action, z, z.astype(bool), z.astype(bool), obs, z, z.astype(bool), z,
                      z.astype(jnp.int32), z.astype(bool))
    hp = {"vf_coef": 0.5, "ent_coef": 0.01}
    masked, _ = actor_critic_loss(ac, params, traj, adv, targets, hp, True, mask)
    keep = np.nonzero(np.asarray(mask).reshape(-1))[0]
    flat = jax.tree.map(lambda x: x.reshape((8, *x.shape[2:]))[keep][:, None], traj)
    alone, _ = actor_critic_loss(ac, params, flat, adv.reshape(8)[keep][:, None],
                                 targets.reshape(8)[keep][:, None], hp, True)
    np.testing.assert_allclose(masked, alone, rtol=1e-5)
    unmasked, _ = actor_critic_loss(ac, params, traj, adv, targets, hp, True)
    assert abs(float(unmasked) - float(masked)) > 1e-4  # the mask changes the loss


def test_atari_refuses_what_it_cannot_run(capsys):
    from jaxrl.train import main

    assert main(["--algo", "ppo", "--env", "ALE/Pong-v5"]) == 2
    assert "ppo does not train on Atari yet" in capsys.readouterr().err
    assert main(["--algo", "dqn", "--env", "ALE/Pong-v5", "--num-seeds", "2"]) == 2
    assert "one seed per process" in capsys.readouterr().err
    assert main(["--algo", "dqn", "--env", "ALE/Pong-v5", "--stacked-forward"]) == 2
    assert "--stacked-forward works with MLP nets only" in capsys.readouterr().err
    assert main(["--algo", "dqn", "--env", "ALE/Pong-v5", "--layer-norm"]) == 2
    assert "layer_norm applies to the MLP Q-network" in capsys.readouterr().err
