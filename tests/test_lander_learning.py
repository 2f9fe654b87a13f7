"""One short training run per lander improves on a random policy by a stated margin (CPU budget),
through `benchmarks/landers.py`, so that the script the GPU runs is exercised here too.

DQN at its default config (spelled out, so that a lander preset tuned for longer runs does not
change it), 8 envs, one seed, 30k env steps, the full solver (about 80 s here, compile included). The random policies' mean returns were measured with
`jaxrl.evaluate.run_episodes` over 64 episodes of uniform random actions (standard error about
14): LunarLander-v3 -176 (the suite checks our random-policy statistics against Box2D's in
test_lander.py), MarsLander-v0 -234 (measured before the Mars observation's y moved to the
resting height, which shifts an episode's shaping by at most 150 x 0.036 = 5.4). Measured after
training (16 greedy episodes): LunarLander-v3 +92, MarsLander-v0 +182 (+27 before that change),
so both pass the margin of 150 by more than 100.
"""

import os
import sys

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                "benchmarks"))

import landers  # noqa: E402
import mars_endings  # noqa: E402
import mars_rest  # noqa: E402

RANDOM_POLICY_RETURN = {"LunarLander-v3": -176.0, "MarsLander-v0": -234.0}
MARGIN = 150.0
SHORT_RUN = ("--num-envs 8 --gradient-steps 1 --batch-size 128 --target-update-period 100 "
             "--lr 1e-3 --hidden 64,64 --exploration-fraction 0.2 --eps-end 0.05 --no-layer-norm")
# The Mars DQN preset also observes the sleep timer; the short run keeps the spec's observation.
ENV_FLAGS = {"MarsLander-v0": " --env-param observe_rest=false"}


@pytest.mark.parametrize("env_id", sorted(RANDOM_POLICY_RETURN))
def test_dqn_beats_a_random_policy_on_each_lander(env_id, tmp_path):
    extra = SHORT_RUN + ENV_FLAGS.get(env_id, "")
    results = landers.main(["--runs", f"dqn:{env_id}", "--seeds", "1", "--total-steps", "30000",
                            "--eval-episodes", "16", "--extra", extra,
                            "--out", str(tmp_path), "--json", str(tmp_path / "landers.json"),
                            "--results", str(tmp_path / "records.json")])
    (row,) = results["rows"]
    print(env_id, row)
    assert row["env"] == env_id and row["seeds"] == 1 and row["env_steps_per_seed"] >= 30_000
    assert len(row["successes_per_seed"]) == 1 and row["train_s_with_compile"] > 0
    # DQN is also evaluated as trained (epsilon-greedy at its final epsilon): a second set of
    # episodes, its landings counted like the greedy ones.
    (sampled,) = row["sampled_successes_per_seed"]
    assert 0 <= sampled <= 16 and row["sampled_return_median"] == row["sampled_return_per_seed"][0]
    assert (tmp_path / f"{env_id}_dqn" / "metrics.csv").exists()
    # The script's run folder is a run folder: its config re-creates the run (for --config,
    # --resume and `python -m jaxrl.evaluate`).
    from jaxrl.flags import parse_args

    run, cfg, _ = parse_args(["--config", str(tmp_path / f"{env_id}_dqn" / "config.json")])
    assert (run.algo, run.env, run.total_steps, cfg.num_envs) == ("dqn", env_id, 30_000, 8)
    assert (tmp_path / "landers.json").exists()
    import json

    import records  # benchmarks/records.py: the run's record, in the file it was given

    (record,) = json.load(open(tmp_path / "records.json"))
    assert records.problems(record) == [] and record["seeds"] == 1, record
    assert record["return_per_seed"][0] == pytest.approx(row["eval_return_mean"], abs=1e-3)
    assert row["eval_return_mean"] >= RANDOM_POLICY_RETURN[env_id] + MARGIN, row
    if env_id.startswith("MarsLander"):
        # benchmarks/mars_rest.py reads the same run folder (a short look: its numbers mean
        # something on trained agents only).
        out = tmp_path / "rest.json"
        rest = mars_rest.main([str(tmp_path / f"{env_id}_dqn"), "--episodes", "4", "--steps",
                               "20", "--json", str(out)])
        assert out.exists() and rest["gamma"] == cfg.gamma == 0.99
        assert rest["hover_value"] == pytest.approx(50.0)
        assert 0 <= rest["at_rest_on_flag"] <= rest["flying_at_look"] <= 4
        for name in ("greedy", "engines_off"):
            assert 0 <= rest[name]["landed"] <= rest["at_rest_on_flag"]
        shares = rest["engines_off"]["greedy_no_engine_share"]
        assert list(shares) == ["0-4", "5-9", "10-19", "20-39"]
        assert all(v is None or 0.0 <= v <= 1.0 for v in shares.values())
        assert shares["20-39"] is None  # a 20-step look has no step 20 or later
        # benchmarks/mars_endings.py too: every episode has one ending, every crash one place,
        # and a lander asleep off the flag rests outside the landing zone.
        both = mars_endings.main([str(tmp_path / f"{env_id}_dqn"), "--episodes", "8",
                                  "--all-seeds"])
        (ends,) = both["seeds"]  # the run's one seed, its totals the same numbers
        assert ends["seed_index"] == 0 and both["total"]["endings"] == ends["endings"]
        assert both["total"]["crashes"] == ends["crashes"]
        assert sum(ends["endings"].values()) == 8
        assert sum(ends["crashes"].values()) == ends["endings"]["crashed"]
        assert len(ends["asleep_distance_in_zones"]) == ends["endings"]["asleep_off_flag"]
        assert all(d >= 1.0 for d in ends["asleep_distance_in_zones"])
        # A touchdown per ending at most as many as its episodes; none for an unseen ending.
        for name, t in ends["touchdown"].items():
            assert t is None or 1 <= t["episodes"] <= ends["endings"][name]


def test_the_endings_of_several_seeds_add_up():
    seed = [{"endings": {"landed": 40, "crashed": 6, "asleep_off_flag": 4},
             "crashes": {"tipped_on_pad": 5, "hard_landing_on_pad": 0, "on_terrain": 1,
                         "out_of_frame": 0},
             "asleep_distance_in_zones": [1.2, 3.0, 1.05, 2.0]},
            {"endings": {"landed": 47, "crashed": 2, "asleep_off_flag": 1},
             "crashes": {"tipped_on_pad": 0, "hard_landing_on_pad": 1, "on_terrain": 0,
                         "out_of_frame": 1},
             "asleep_distance_in_zones": [1.1]}]
    t = mars_endings.totals(seed)
    assert t["endings"] == {"landed": 87, "crashed": 8, "asleep_off_flag": 5}
    assert t["crashes"] == {"tipped_on_pad": 5, "hard_landing_on_pad": 1, "on_terrain": 1,
                            "out_of_frame": 1}
    assert t["asleep_distance_in_zones"] == [1.05, 1.1, 1.2, 2.0, 3.0]


def test_a_sweeps_runs_are_named_by_member_and_seed():
    # jaxrl.loop's order: run r is member r // seeds, seed r % seeds.
    assert mars_endings.run_label(3, 8, 8) == ("seed 3", {})
    assert mars_endings.run_label(0, 4, 2) == ("member 0 seed 0", {"member": 0, "seed": 0})
    assert mars_endings.run_label(5, 6, 2) == ("member 2 seed 1", {"member": 2, "seed": 1})


def test_a_crash_is_placed_by_the_landers_last_state():
    import numpy as np

    from envs.lander.mars import MarsLanderParams

    p = MarsLanderParams()  # 20 m wide, a 5 m pad: 0.25 either side of the flag in obs units
    #                x      y    vx   vy  angle  w   l1   l2
    obs = np.array([[0.10, -0.04, 0.0, -0.3, 1.6, 0.9, 0.0, 1.0],   # tipped over on the pad
                    [-0.20, -0.03, 0.0, -0.9, 0.1, 0.0, 1.0, 1.0],  # upright, too fast
                    [0.40, 0.10, 0.2, -0.5, 0.3, 0.1, 0.0, 0.0],    # beyond the pad
                    [0.60, 0.50, 0.9, 0.0, 0.2, 0.0, 0.0, 0.0],     # past the world's right
                    [0.00, 1.40, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0]])    # above the frame
    out_of_frame = np.array([False, False, False, True, True])  # the env's out_of_bounds
    places = mars_endings.crash_places(obs, out_of_frame, p, tip=0.8)
    assert list(places) == list(mars_endings.CRASH_PLACES)
    table = np.stack([places[k] for k in mars_endings.CRASH_PLACES], 1)
    np.testing.assert_array_equal(table, [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0],
                                          [0, 0, 0, 1], [0, 0, 0, 1]])


def test_a_touchdown_is_described_in_metres_per_second_and_landing_zones():
    import numpy as np

    from envs.lander.mars import MarsLanderParams

    p = MarsLanderParams()  # 20 m x 13.3 m at 50 fps: vx obs = v / 5, vy obs = v / 7.5
    #                 x      y    vx    vy   angle   w    l1   l2
    obs = [[0.06, 0.01, 0.20, -0.20, 0.10, -0.40, 1.0, 0.0],
           [-0.02, 0.00, -0.40, -0.10, -0.30, 0.20, 0.0, 1.0],
           [0.10, 0.02, 0.00, -0.60, 0.20, 0.00, 1.0, 1.0]]
    t = mars_endings.touchdown(obs, p)
    # Medians: |x| 0.06 -> 1.2 zones; |vx| 0.2 -> 1.0 m/s; -vy 0.2 -> 1.5 m/s; |angle| 0.2;
    # |w| 0.2 -> 0.2 * 50 / 20 = 0.5 rad/s.
    assert t == pytest.approx({"x_in_zones": 1.2, "side_speed": 1.0, "down_speed": 1.5,
                               "tilt": 0.2, "spin": 0.5, "episodes": 3})
    assert mars_endings.touchdown(np.zeros((0, 8)), p) is None


def test_the_mars_scripts_refuse_a_folder_without_a_run_in_one_line_naming_themselves(tmp_path):
    for script, name in ((mars_endings, "mars_endings.py"), (mars_rest, "mars_rest.py")):
        with pytest.raises(SystemExit) as e:
            script.main([str(tmp_path)])
        assert str(e.value) == f"{name}: error: no config.json in {tmp_path}"


def test_the_mars_scripts_check_the_run_before_they_build_it(tmp_path):
    """benchmarks/common.load_run: the env and seed checks come before the checkpoint is looked
    for, and a Mars run without one says so; a config.json alone is enough to reach each."""
    import json

    def folder(name, env):
        run_dir = tmp_path / name
        run_dir.mkdir()
        (run_dir / "config.json").write_text(json.dumps({"algo": "dqn", "env": env,
                                                         "num_seeds": 2}))
        return str(run_dir)

    cartpole, mars = folder("cartpole", "CartPole-v1"), folder("mars", "MarsLander-v0")
    cases = [([cartpole], f"{cartpole} trained CartPole-v1, not a Mars lander"),
             ([mars, "--seed-index", "2"], "--seed-index 2 is outside the run's 2 seed(s)"),
             ([mars], f"{mars} has no checkpoint")]
    for script, name in ((mars_endings, "mars_endings.py"), (mars_rest, "mars_rest.py")):
        for argv, message in cases:
            with pytest.raises(SystemExit) as e:
                script.main(argv)
            assert str(e.value) == f"{name}: error: {message}"
