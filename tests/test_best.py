"""`--keep-best` (jaxrl.best): each seed keeps the policy of its best chunk, success rate first.

Hand-made chunk metrics and a fake agent whose policy params are its state, so which chunk
wins is known in advance; the training-level checks (the kept params are those of the chosen
chunk's checkpoint, a killed and resumed run keeps the same best) are in test_resume.py."""

from types import SimpleNamespace

import jax.numpy as jnp
import numpy as np

from jaxrl.best import BestPolicy, beats, chunk_scores, or_final

FAKE = SimpleNamespace(policy_params=lambda state: state)


def _metrics(episodes, successes, return_sum):
    return {"episodes": np.array(episodes), "successes": np.array(successes),
            "return_sum": np.array(return_sum, np.float64)}


def test_a_chunk_scores_its_success_rate_then_its_mean_return_and_nothing_without_episodes():
    m = _metrics([4, 0, 2], [1, 0, 2], [40.0, 0.0, -10.0])
    np.testing.assert_array_equal(chunk_scores(m, True), [[0.25, 10.0], [-np.inf, -np.inf],
                                                          [1.0, -5.0]])
    # An env without a success rule ranks by return alone.
    np.testing.assert_array_equal(chunk_scores(m, False)[[0, 2]], [[0.0, 10.0], [0.0, -5.0]])
    best = np.array([[0.5, 0.0], [0.5, 0.0], [0.5, 0.0], [0.5, 0.0]])
    score = np.array([[0.6, -99.0], [0.5, 1.0], [0.5, 0.0], [0.4, 99.0]])
    np.testing.assert_array_equal(beats(score, best), [True, True, False, False])


def test_each_seed_keeps_the_policy_of_its_best_chunk(tmp_path):
    path = str(tmp_path / "best.msgpack")
    template = {"w": jnp.zeros((3, 2))}
    best = BestPolicy(FAKE, True, template, path, steps_per_chunk=100)
    # Chunk i's params are i + 1 for every seed; per seed (episodes, successes, return_sum):
    chunks = [
        _metrics([10, 0, 10], [1, 0, 0], [-100.0, 0.0, 50.0]),   # seed 1: no episode yet
        _metrics([10, 10, 10], [5, 0, 0], [-500.0, 10.0, 40.0]),  # seed 0: rate 0.5 wins
        _metrics([10, 10, 10], [5, 0, 0], [900.0, 30.0, 60.0]),   # ties on rate: return wins
        _metrics([10, 10, 10], [4, 0, 1], [990.0, 20.0, -90.0]),  # seed 2: a success, any return
    ]
    for i, m in enumerate(chunks):
        best(SimpleNamespace(index=i, metrics=m), {"w": jnp.full((3, 2), i + 1.0)})
    np.testing.assert_array_equal(best.chunks, [2, 2, 3])
    np.testing.assert_array_equal(best.params["w"], [[3.0, 3.0], [3.0, 3.0], [4.0, 4.0]])
    np.testing.assert_allclose(best.scores, [[0.5, 90.0], [0.0, 3.0], [0.1, -9.0]])
    extra = best.extra()
    assert extra["env_steps_per_seed"] == [300, 300, 400]
    assert extra["score_success_rate_per_seed"] == [0.5, 0.0, 0.1]
    # A resumed run carries on from the saved file: same params, scores and chunks, and a
    # chunk that only equals a seed's best does not replace it.
    again = BestPolicy(FAKE, True, template, path, steps_per_chunk=100)
    np.testing.assert_array_equal(again.params["w"], best.params["w"])
    np.testing.assert_array_equal(again.scores, best.scores)
    again(SimpleNamespace(index=4, metrics=chunks[2]), {"w": jnp.full((3, 2), 9.0)})
    np.testing.assert_array_equal(again.chunks, [2, 2, 3])


def test_no_file_is_written_before_a_seed_has_a_scored_chunk(tmp_path):
    path = tmp_path / "best.msgpack"
    best = BestPolicy(FAKE, False, {"w": jnp.zeros((2,))}, str(path))
    best(SimpleNamespace(index=0, metrics=_metrics([0, 0], [0, 0], [0.0, 0.0])),
         {"w": jnp.ones((2,))})
    assert best.params is None and not path.exists()
    assert best.extra()["env_steps_per_seed"] == [None, None]
    # The end of the run then plays each seed's final policy; a seed with a best chunk its best.
    final = {"w": np.array([7.0, 8.0])}
    assert or_final(best.params, best.chunks, final) is final
    np.testing.assert_array_equal(or_final({"w": np.array([1.0, 2.0])}, [-1, 5], final)["w"],
                                  [7.0, 2.0])


def test_a_scorer_replaces_the_training_episodes():
    # The chunks' training episodes favour chunk 0; the scorer (a stand-in for
    # --keep-best-episodes' greedy episodes) scores each seed by its params: chunk 1 for seed 0
    # (params 2), chunk 0 for seed 1 (params 1, negated by the scorer).
    calls = []

    def scorer(index, params):
        calls.append(index)
        w = np.asarray(params["w"])[:, 0]
        return np.stack([np.zeros(2), w * np.array([1.0, -1.0])], axis=1)

    best = BestPolicy(FAKE, True, {"w": jnp.zeros((2, 1))}, scorer=scorer,
                      scored_by="2 greedy episodes per chunk")
    metrics = [_metrics([5, 5], [5, 5], [50.0, 50.0]), _metrics([5, 5], [0, 0], [0.0, 0.0])]
    for i, m in enumerate(metrics):
        best(SimpleNamespace(index=i, metrics=m), {"w": jnp.full((2, 1), i + 1.0)})
    assert calls == [0, 1]
    np.testing.assert_array_equal(best.chunks, [1, 0])
    np.testing.assert_array_equal(best.params["w"], [[2.0], [1.0]])
    assert best.extra()["scored_by"] == "2 greedy episodes per chunk"
    assert best.extra()["score_return_per_seed"] == [2.0, -1.0]


def test_keep_best_episodes_scores_each_chunk_by_greedy_episodes_of_its_own(tmp_path):
    # A short CartPole run: each seed's kept score is what its kept params play on the greedy
    # episodes of the chunk that chose them (the keys of that chunk, not the final evaluation's),
    # and the summary says how the chunks were scored.
    from jaxrl import evaluate
    from jaxrl.best import episode_scores
    from jaxrl.flags import parse_args
    from jaxrl.run import selection_key, setup, train

    run, cfg, _ = parse_args(["--algo", "a2c", "--env", "CartPole-v1", "--num-seeds", "2",
                              "--total-steps", "24000", "--chunk-updates", "50",
                              "--eval-episodes", "4", "--keep-best-episodes", "6",
                              "--checkpoint-every", "0"])
    assert run.keep_best  # implied
    summary = train(run, cfg, out_dir=str(tmp_path / "run"))
    b = summary["best_policy"]
    assert b["scored_by"] == "6 greedy episodes per chunk"
    assert all(c >= 0 for c in b["chunks"])
    s = setup(run, cfg)
    params = summary["best_policy_params"]
    for seed, chunk in enumerate(b["chunks"]):
        result = evaluate.evaluate_params(s.algo, s.env, s.env_params, params,
                                          selection_key(run, chunk), 6)
        score = episode_scores(evaluate.success(run.env, result, s.env_params), result.returns)
        np.testing.assert_allclose(score[seed], b["scores"][seed], rtol=1e-6)
    assert (tmp_path / "run" / "best_policy.msgpack").exists()
