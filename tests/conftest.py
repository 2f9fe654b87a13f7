import os
import shutil
import sys
import tempfile

os.environ.setdefault("JAX_PLATFORMS", "cpu")
sys.path.insert(0, os.path.dirname(__file__))

# One XLA compile per distinct program for the whole session. A test that builds a program again
# (in a fresh closure, or in a CLI subprocess that resumes or evaluates a run an earlier process
# trained) gets the executable from the cache (~70 s of the suite). jax's persistent cache keys
# on the lowered program (and jax's version and flags), so a hit is the same executable. The
# folder is new for each session (made here, in the controller, before pytest-xdist starts its
# workers, which inherit it; subprocesses inherit it too) and removed at the end. Tracing and
# lowering still run every time, so the tests that count traces ("compiles once") are unchanged.
_OWN_CACHE = "JAX_COMPILATION_CACHE_DIR" not in os.environ
if _OWN_CACHE:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="jaxrl-test-xla-cache-")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")
if _OWN_CACHE:
    # A hit logs two C++ lines on stderr (the CPU features XLA tunes for, which is not an ISA
    # mismatch on this same machine): they would break the tests that a CLI prints one clean line.
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")

# Before jax starts its CPU backend: see envs/_platform.py.
from envs._platform import avoid_cpu_deadlock  # noqa: E402

avoid_cpu_deadlock()


def pytest_unconfigure(config):
    if _OWN_CACHE and not hasattr(config, "workerinput"):  # the controller, after every worker
        shutil.rmtree(os.environ["JAX_COMPILATION_CACHE_DIR"], ignore_errors=True)


# The fast tier, `python -m pytest -m "not slow"`: these files train agents to a learning bar,
# run lander programs (each compiles for tens of seconds on a CPU) or run CLIs end to end in
# subprocesses; the full suite (the README's test command, what CI runs) includes them.
SLOW_FILES = {"test_learning.py", "test_lander_learning.py", "test_resume.py", "test_a3c.py",
              "test_bad_input.py", "test_sharding.py", "test_benchmarks.py", "test_lander.py",
              "test_mars.py", "test_brax.py", "test_atari.py", "test_pbt.py"}


# and single tests of 15 s or more on a 2-core CPU (compiles of lander programs or whole CLI runs)
SLOW_TESTS = {
    "test_a_million_random_steps_stay_finite_and_inside_the_space[MarsLanderContinuous-v0]",
    "test_vmap_over_a_batch_of_params[MarsLander-v0]",
    "test_gymnasiums_env_checker_passes[MarsLanderContinuous-v0]",
    "test_gymnasiums_env_checker_passes[LunarLander-v3]",
    "test_evaluate_a_run_folder_prints_success_and_writes_a_gif",
    "test_a_second_run_loads_its_programs_from_the_compile_cache",
    "test_default_run_solves_cartpole_and_writes_the_run_folder",
    "test_a_gif_says_how_each_of_its_episodes_ended",
    "test_episodic_reinforce_counts_the_episodes_sure_to_end_in_the_window",
    "test_same_seed_gives_identical_parameters_rolled_or_unrolled",
    "test_the_library_snippet_runs",
    "test_vmapped_seed_equals_a_single_run",
    "test_a_2x2_sweep_of_4_seeds_compiles_once_and_equals_separate_runs",
    "test_a_resumed_run_with_reward_normalisation_is_bit_for_bit",
    "test_dqn_updates_fused_or_unrolled_equal_the_plain_ones",
    "test_eight_seeds_compile_once",
    "test_ddpg_folds_every_observation_and_acts_on_the_standardised_one",
    "test_the_cli_says_when_it_compiles",
    "test_resetting_only_the_envs_that_ended_equals_the_per_env_select",
    "test_keep_best_episodes_scores_each_chunk_by_greedy_episodes_of_its_own",
    "test_off_policy_defaults_run_from_the_command_line",
    "test_ppo_with_normalised_observations_and_a_reward_scale_trains_and_evaluates",
    "test_reinforce_and_a3c_take_observation_normalisation",
    "test_eight_seeds_train_in_one_compiled_program",
    "test_reward_normalisation_lives_in_the_state_and_vmaps_over_seeds",
    "test_yaml_config_and_tensorboard_event_files",
    "test_ppo_learns_cartpole_through_the_host_path",
    "test_a_resumed_sac_run_with_n_step_targets_and_obs_normalisation_is_bit_for_bit",
    "test_the_scale_recipe_runs_end_to_end_at_a_small_size[td3]",
    "test_the_scale_recipe_runs_end_to_end_at_a_small_size[sac]",
    "test_the_scale_recipe_runs_end_to_end_at_a_small_size[ddpg]",
}


def pytest_collection_modifyitems(config, items):
    import pytest

    for item in items:
        if os.path.basename(str(item.fspath)) in SLOW_FILES or item.name in SLOW_TESTS:
            item.add_marker(pytest.mark.slow)
