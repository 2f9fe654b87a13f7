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
    assert extra["train_success_rate_per_seed"] == [0.5, 0.0, 0.1]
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
