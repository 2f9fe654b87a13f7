"""The training loop: one compile for many seeds, reproducibility, metric reduction, chunking."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from jaxrl import loop
from jaxrl.agents import a2c, reinforce
from jaxrl.rollout import Transition


def _trainer(num_seeds, updates_per_chunk=5, unroll=1):
    env, params = envs.make("CartPole-v1")
    algo = a2c.make(env, params, a2c.A2CConfig(num_envs=4, rollout_len=8))
    return loop.make_train(algo, num_seeds, updates_per_chunk, unroll=unroll)


def test_eight_seeds_train_in_one_compiled_program():
    trainer = _trainer(8)
    states = trainer.init(jax.random.key(0))
    states, history = loop.run(trainer, states, num_chunks=3)
    assert trainer.traces == 1  # one trace -> one compile for all 8 seeds and all chunks
    assert history[-1].metrics["loss"].shape == (8,)
    # The seeds are different runs: their parameters differ.
    w = jax.tree.leaves(states.params)[0]
    assert not np.allclose(w[0], w[1])


def test_the_init_program_compiled_at_level_1_makes_the_default_compiles_states():
    """On the CPU the first states' program compiles with LLVM at level 1 (`loop.
    init_compiler_options`): a shorter compile, the same states bit for bit as the default
    level's (DDPG: its actor, critic, target nets, optimizer states and replay buffer)."""
    from jaxrl.agents import ddpg

    env, params = envs.make("Pendulum-v1")
    algo = ddpg.make(env, params, ddpg.DDPGConfig(num_envs=4))
    trainer = loop.make_train(algo, 2, 5)
    assert loop.init_compiler_options() == {"xla_backend_optimization_level": 1}
    keys, hp = trainer.init_args(jax.random.key(3))
    ours = trainer.init_batch(keys, hp)
    default = jax.jit(jax.vmap(algo.init))(keys, hp)
    leaves = [jax.tree.leaves(s) for s in (ours, default)]
    assert len(leaves[0]) == len(leaves[1]) > 10
    for a, b in zip(*leaves, strict=True):
        if jax.dtypes.issubdtype(a.dtype, jax.dtypes.prng_key):
            a, b = jax.random.key_data(a), jax.random.key_data(b)
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_same_seed_gives_identical_parameters_rolled_or_unrolled():
    """Two runs from one seed end with identical parameters. A third runs 2 updates per
    iteration of the chunk's loop (`unroll`, 5 updates a chunk: a remainder too): a different
    program with the same arithmetic, so the same parameters up to float rounding."""
    rolled, unrolled = _trainer(2), _trainer(2, unroll=2)
    finals = []
    for trainer in (rolled, rolled, unrolled):
        states = trainer.init(jax.random.key(42))
        start = jax.tree.map(np.asarray, states.params)  # before the chunks donate them
        states, history = loop.run(trainer, states, num_chunks=2)
        finals.append(jax.tree.map(np.asarray, (states.params, history[-1].metrics["loss"])))
    first = lambda p: p["policy"]["params"]["MLP_0"]["Dense_0"]["kernel"]  # noqa: E731
    assert not np.allclose(first(finals[0][0]), first(start), atol=1e-4)  # it learned
    jax.tree.map(np.testing.assert_array_equal, finals[0], finals[1])
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6),
                 finals[0], finals[2])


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
        episode_success=jnp.zeros((5, 1), bool),
    )
    returns, complete, cut = reinforce.monte_carlo_returns(traj, 0.5)
    np.testing.assert_allclose(returns[:3, 0], [1 + 0.5 + 0.25, 1.5, 1.0])
    np.testing.assert_array_equal(complete[:, 0], [True, True, True, False, False])
    assert not cut.any()


def test_reinforce_bootstraps_a_time_limit_cut_from_the_value():
    # One env, 5 steps: an episode cut by the time limit at step 1 (V(s_cut) = 4), then one
    # that terminates at step 3, then an unfinished one. Rewards 1, gamma 0.5.
    term = jnp.array([[0], [0], [0], [1], [0]], bool)
    trunc = jnp.array([[0], [1], [0], [0], [0]], bool)
    done = term | trunc
    traj = Transition(
        obs=jnp.zeros((5, 1, 1)), action=jnp.zeros((5, 1), jnp.int32),
        reward=jnp.ones((5, 1)), terminated=term, truncated=trunc,
        next_obs=jnp.zeros((5, 1, 1)), log_prob=jnp.zeros((5, 1)), episode_done=done,
        episode_return=jnp.zeros((5, 1)), episode_length=jnp.zeros((5, 1), jnp.int32),
        episode_success=jnp.zeros((5, 1), bool),
    )
    value = jnp.full((5, 1), 4.0)
    returns, complete, cut = reinforce.monte_carlo_returns(traj, 0.5, value)
    # step 1: 1 + 0.5 * 4 = 3; step 0: 1 + 0.5 * 3 = 2.5; steps 2-3 end by termination.
    np.testing.assert_allclose(returns[:4, 0], [2.5, 3.0, 1.5, 1.0])
    np.testing.assert_array_equal(complete[:, 0], [True, True, True, True, False])
    np.testing.assert_array_equal(cut[:, 0], [True, True, False, False, False])
    # Without a bootstrap the cut episode's returns stop at the cut (REINFORCE then leaves
    # those steps out: `cut`).
    returns, _, _ = reinforce.monte_carlo_returns(traj, 0.5)
    np.testing.assert_allclose(returns[:2, 0], [1.5, 1.0])


def test_episodic_reinforce_counts_the_episodes_sure_to_end_in_the_window():
    # Two envs, 6 steps: env 0's episodes end at steps 1 and 4, env 1's at step 5 (truncated).
    done = jnp.array([[0, 0], [1, 0], [0, 0], [0, 0], [1, 0], [0, 1]], bool)
    np.testing.assert_array_equal(reinforce.episode_starts(_episodes(done, done)),
                                  [[0, 0], [0, 0], [2, 0], [2, 0], [2, 0], [5, 0]])
    # Every update resets the envs. At a 500-step window (CartPole's limit, rollout_len 0) each
    # of 4 envs finishes exactly one counted episode per update; at 1,000 steps, every episode
    # that starts by step 500 counts; run on across windows, those that fit in one.
    env, params = envs.make("CartPole-v1")
    counts, used = {}, {}
    for episodic, rollout_len in ((True, 0), (True, 1000), (False, 500)):
        cfg = reinforce.ReinforceConfig(num_envs=4, episodic=episodic, rollout_len=rollout_len)
        algo = reinforce.make(env, params, cfg)
        trainer = loop.make_train(algo, 1, 2)
        _, history = loop.run(trainer, trainer.init(jax.random.key(0)), num_chunks=1)
        counts[episodic, rollout_len] = float(history[-1].metrics["episodes"][0])
        used[episodic, rollout_len] = float(history[-1].metrics["used_fraction"][0])
        assert algo.steps_per_update == 4 * (rollout_len or 500)
    assert counts[True, 0] == 2 * 4
    assert counts[True, 1000] > 2 * 4 * 10  # early CartPole episodes last ~20 steps
    assert counts[False, 500] > 2 * 4 * 10
    assert used[True, 0] < 0.2 < 0.4 < used[True, 1000]  # a longer window loses fewer steps
    short = reinforce.ReinforceConfig(num_envs=4, rollout_len=200, episodic=True)
    with pytest.raises(ValueError, match="episode limit"):
        reinforce.make(env, params, short)
    reinforce.make(env, params, dataclasses.replace(short, episodic=False))
    # rollout_len 0: the limit when episodic; windows that run on keep at least 500 steps.
    mc, mc_params = envs.make("MountainCar-v0")  # a 200-step limit
    for episodic, steps in ((True, 200), (False, 500)):
        cfg = reinforce.ReinforceConfig(num_envs=1, episodic=episodic)
        assert reinforce.make(mc, mc_params, cfg).steps_per_update == steps


def _episodes(done, success):
    done, success = jnp.asarray(done, bool), jnp.asarray(success, bool)
    z = jnp.zeros(done.shape)
    return Transition(obs=z[..., None], action=z.astype(jnp.int32), reward=z, terminated=done,
                      truncated=z.astype(bool), next_obs=z[..., None], log_prob=z,
                      episode_done=done, episode_return=z, episode_length=z.astype(jnp.int32),
                      episode_success=success & done)


def test_episodes_are_ranked_by_step_then_env_and_composed_over_updates():
    from jaxrl.rollout import EARLY_EPISODES, NO_SUCCESS, compose_episode_order, episode_metrics

    # [T=3, N=2]: episodes end at (t0, env1) fail, (t2, env0) success, (t2, env1) fail.
    m1 = episode_metrics(_episodes([[0, 1], [0, 0], [1, 1]], [[0, 0], [0, 0], [1, 0]]))
    assert int(m1["episodes"]) == 3 and int(m1["successes"]) == 1
    np.testing.assert_array_equal(m1["success_seq"][:4], [False, True, False, False])
    np.testing.assert_array_equal(m1["success_seq_valid"][:4], [True, True, True, False])
    assert int(m1["first_success_rank"]) == 1 and m1["success_seq"].shape == (EARLY_EPISODES,)
    m0 = episode_metrics(_episodes([[1, 0], [0, 1], [0, 0]], [[0, 0], [0, 0], [0, 0]]))
    assert int(m0["first_success_rank"]) == NO_SUCCESS
    # Two updates, m0 then m1: m1's episodes come after m0's two.
    stacked = jax.tree.map(lambda a, b: jnp.stack([a, b]), m0, m1)
    seq, valid, first = compose_episode_order(stacked["episodes"], stacked["success_seq"],
                                              stacked["success_seq_valid"],
                                              stacked["first_success_rank"])
    np.testing.assert_array_equal(seq[:6], [False, False, False, True, False, False])
    assert int(valid.sum()) == 5 and int(first) == 3
    # The loop's chunk reduction does the same.
    reduced = loop.reduce_metrics(stacked)
    assert int(reduced["first_success_rank"]) == 3 and int(reduced["successes"]) == 1


def test_training_success_counts_the_first_hundred_episodes_across_chunks_and_resumes():
    from jaxrl.logging import TrainingSuccess
    from jaxrl.rollout import EARLY_EPISODES, NO_SUCCESS

    def chunk(n_episodes, successes_at):
        seq = np.zeros((1, EARLY_EPISODES), bool)
        for i in successes_at:
            if i < EARLY_EPISODES:
                seq[0, i] = True
        valid = (np.arange(EARLY_EPISODES) < n_episodes)[None]
        first = min(successes_at) if successes_at else NO_SUCCESS
        return loop.ChunkInfo(0, 3, 0, 0.0, {"episodes": np.array([n_episodes]),
                                             "successes": np.array([len(successes_at)]),
                                             "success_seq": seq, "success_seq_valid": valid,
                                             "first_success_rank": np.array([first])})

    tracker = TrainingSuccess(1, enabled=True)
    c1, c2, c3 = chunk(60, []), chunk(70, [10, 20, 45]), chunk(5, [0, 1, 2, 3, 4])
    for c in (c1, c2):
        tracker(c)
    # First success: the 11th episode of chunk 2, i.e. episode 60 + 11 = 71 overall (1-based).
    assert c2.metrics["first_success_episode"][0] == 71
    # Of the first 100 episodes, chunk 2 contributes its first 40: successes at 10 and 20 only.
    assert c2.metrics["successes_first_100"][0] == 2
    assert c2.metrics["success_ratio_first_100"][0] == 0.02
    assert "success_seq" not in c2.metrics and c2.metrics["train_episodes"][0] == 130
    # Resumed from the kept rows, it goes on the same as the uninterrupted tracker.
    rows = {k: np.array([[c2.metrics[k][0]]]) for k in
            ("train_episodes", "first_success_episode", "successes_first_100")}
    resumed = TrainingSuccess(1, enabled=True, resume_from=rows)
    c3b = chunk(5, [0, 1, 2, 3, 4])
    tracker(c3)
    resumed(c3b)
    assert c3.metrics["first_success_episode"][0] == c3b.metrics["first_success_episode"][0] == 71
    assert c3.metrics["successes_first_100"][0] == c3b.metrics["successes_first_100"][0] == 2
    assert tracker.summary() == resumed.summary() == {
        "train_first_success_episode_per_seed": [71],
        "train_success_ratio_first_100_per_seed": [0.02]}
    # Without a success rule the raw metrics are dropped and nothing is added.
    off = TrainingSuccess(1, enabled=False)
    c = chunk(3, [1])
    off(c)
    assert set(c.metrics) == {"episodes"}


class _ClockTrainer:
    """A trainer whose every chunk takes `seconds` on a fake clock (no program runs)."""

    def __init__(self, clock, seconds):
        self.clock, self.seconds, self.steps_per_chunk = clock, seconds, 5

    def chunk(self, states):
        self.clock[0] += self.seconds
        return states + 1, {}


def test_the_time_limit_stops_before_a_chunk_that_would_end_past_it(monkeypatch, capsys):
    """Chunks of 10 s under --time-limit 35 stop after the third (ending at 30 s: a fourth would
    end at 40), under 40 after the fourth; each ChunkInfo says how long its chunk took. A chunk
    long for the limit is said once on stderr with the --chunk-updates that would fit."""
    from jaxrl.logging import ChunkLengthNote

    clock = [0.0]
    monkeypatch.setattr(loop.time, "perf_counter", lambda: clock[0])
    for limit, chunks in ((35.0, 3), (40.0, 4), (1e-3, 1), (None, 10)):
        clock[0] = 0.0
        states, history = loop.run(_ClockTrainer(clock, 10.0), 0, 10, start_time=0.0,
                                   time_limit=limit)
        assert states == chunks and len(history) == chunks and history[-1].last, limit
        assert [h.seconds for h in history] == [10.0] * chunks
        assert history[-1].wall_time == 10.0 * chunks

    clock[0] = 0.0
    note = ChunkLengthNote(35.0, 40)
    loop.run(_ClockTrainer(clock, 10.0), 0, 10, [note], start_time=0.0, time_limit=35.0)
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["jaxrl: a chunk of 40 updates took 10 s, and --time-limit 35 is checked "
                   "between chunks: --chunk-updates 7 would make a chunk about 2 s"]
    clock[0] = 0.0  # a resumed run cannot change its chunks: the note says so
    loop.run(_ClockTrainer(clock, 10.0), 0, 10, [ChunkLengthNote(35.0, 40, resumed=True)],
             start_time=0.0, time_limit=35.0)
    assert capsys.readouterr().err.strip().splitlines() == [
        "jaxrl: a chunk of 40 updates took 10 s, and --time-limit 35 is checked between "
        "chunks: a resumed run keeps its chunks; a new run with --chunk-updates 7 would make "
        "a chunk about 2 s"]
    clock[0] = 0.0  # a chunk short for the limit (or no limit) says nothing
    loop.run(_ClockTrainer(clock, 1.0), 0, 10, [ChunkLengthNote(100.0, 40),
                                                 ChunkLengthNote(0.0, 40)], start_time=0.0)
    assert capsys.readouterr().err == ""
