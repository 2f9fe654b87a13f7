"""Presets are data: every (algo, env) entry of jaxrl/presets/*.yaml resolves into a valid run,
and `--help` shows the values a run of that pair will use."""

from __future__ import annotations

import pytest

from jaxrl.config import ALGORITHMS, algo_config_class, load_presets, preset, validate
from jaxrl.flags import build_parser, parse_args

PRESETS = sorted(load_presets())


@pytest.mark.parametrize("algo,env_id", PRESETS, ids=[f"{a}-{e}" for a, e in PRESETS])
def test_every_preset_resolves(algo, env_id):
    values = load_presets()[(algo, env_id)]
    env = env_id.replace("*", "Pong-v5")  # a family's pattern: any of its ids
    run, cfg, _ = parse_args(["--algo", algo, "--env", env])
    assert run.total_steps == values.get("total_steps", run.total_steps)
    for name, value in values.items():
        if name in ("total_steps", "env_params"):
            continue
        got = getattr(cfg, name)  # a preset names only fields of its algorithm's config ...
        assert got == (tuple(value) if isinstance(value, list) else value), name
        # ... with the config's own type (YAML's 1e-3 would be a string: write 1.0e-3)
        assert type(got) is type(getattr(algo_config_class(algo)(), name)), name
    for name, value in values.get("env_params", {}).items():
        assert run.env_params[name] == value
    validate(run, cfg)  # every check a run passes before it starts (a preset that fails: a bug)


@pytest.mark.parametrize("algo", sorted(ALGORITHMS))
def test_every_algorithms_own_defaults_pass_the_checks(algo):
    """The config class's defaults (what a run of an env no preset names gets) are a valid
    run on a classic task of the algorithm's action space."""
    env = "CartPole-v1" if "discrete" in ALGORITHMS[algo][2] else "Pendulum-v1"
    run, _, _ = parse_args(["--algo", algo, "--env", env])
    validate(run, algo_config_class(algo)())


def test_an_exact_id_before_its_family_pattern():
    assert preset("dqn", "ALE/Breakout-v5") == load_presets()[("dqn", "ALE/*")]
    assert preset("dqn", "NoSuchEnv-v0") == {}


def test_help_shows_the_values_the_run_will_use():
    text = " ".join(build_parser("dqn", "LunarLander-v3").format_help().split())
    assert "(default: 300000, the dqn preset for LunarLander-v3)" in text  # --total-steps
    assert "(default: 0.00063)" in text  # the preset's lr, not the config's 1e-3
    assert "(default: (256, 256))" in text
    plain = " ".join(build_parser("dqn", "NoSuchEnv-v0").format_help().split())
    assert "(default: 0.001)" in plain and "env steps per seed (default: 500000)" in plain
    assert "preset" not in plain
