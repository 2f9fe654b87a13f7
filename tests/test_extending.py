"""Adding an env is its own file plus one registration line: this file is that env's file.

`Corridor` carries its rules (a success rule) and its renderer itself; the test registers it
with one `envs.register` line and trains and evaluates it through the CLI's own code path
(`jaxrl.train.main`, `jaxrl.evaluate.main`), touching nothing else in `envs/` or `jaxrl/`.
"""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

import envs
from envs.core import Box, Discrete, Env, EnvParams, EnvState
from envs.render import JaxRenderer


@struct.dataclass
class CorridorParams(EnvParams):
    length: int = 6  # cells; the agent starts in cell 0, the goal is the last one
    max_steps_in_episode: int = 20


@struct.dataclass
class CorridorState(EnvState):
    position: jax.Array


class Corridor(Env):
    """Walk right (1) or left (0) along a corridor to its end; -0.1 a step, +1 at the goal."""

    id = "Corridor-v0"

    @property
    def default_params(self):
        return CorridorParams()

    def reset_env(self, key, params):
        state = CorridorState(time=jnp.int32(0), position=jnp.int32(0))
        return self.get_obs(state, params), state

    def step_uses_key(self, params):
        return False

    def step_env(self, key, state, action, params):
        position = jnp.clip(state.position + 2 * action - 1, 0, params.length - 1)
        state = state.replace(time=state.time + 1, position=position)
        at_goal = position == params.length - 1
        reward = jnp.where(at_goal, 1.0, -0.1)
        return self.get_obs(state, params), state, reward, at_goal, {}

    def get_obs(self, state, params):
        return jnp.stack([state.position / (params.length - 1), 1.0]).astype(jnp.float32)

    def observation_space(self, params):
        return Box(0.0, 1.0, (2,))

    def action_space(self, params):
        return Discrete(2)

    # Its own rules and frames: what `envs.make`'s users (training, evaluation, GIFs) ask of it.
    def success_rule(self, params):
        return lambda ret, length, term, last: term

    def make_renderer(self, params):
        def draw(state, action):  # one row of cells, the agent's cell white: (8, 8 * length, 3)
            cells = jnp.arange(params.length) == state.position
            row = jnp.repeat(jnp.where(cells, 255, 40).astype(jnp.uint8), 8)
            return jnp.broadcast_to(row[None, :, None], (8, row.shape[0], 3))

        return JaxRenderer(draw)


def test_a_toy_env_with_its_own_rules_trains_and_evaluates_through_the_cli(tmp_path, capsys):
    from jaxrl.evaluate import main as evaluate_main
    from jaxrl.train import main as train_main

    envs.register("Corridor-v0", Corridor)  # the one registration line

    out = tmp_path / "run"
    code = train_main(["--algo", "dqn", "--env", "Corridor-v0", "--num-seeds", "2",
                       "--total-steps", "3000", "--learning-starts", "200", "--num-envs", "4",
                       "--eval-episodes", "8", "--quiet", "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    # The env's success rule reached training and evaluation without a table anywhere else.
    assert summary["eval_success_rate_per_seed"] == [1.0, 1.0], summary
    assert summary["train_first_success_episode_per_seed"] is not None
    assert "success rate 100%" in capsys.readouterr().out

    assert evaluate_main([str(out), "--episodes", "4", "--max-frames", "10"]) == 0
    report = json.loads((out / "eval.json").read_text())
    assert report["success_rate_per_seed"] == [1.0, 1.0]
    # Its renderer drew the GIF: the optimal episode is 5 steps, so 6 frames of 8 x 48 pixels.
    from PIL import Image

    gif = Image.open(report["gif"])
    assert gif.size == (48, 8) and gif.n_frames == 6
    frames = []
    for i in range(gif.n_frames):
        gif.seek(i)
        frames.append(np.asarray(gif.convert("L")))
    bright = [int(np.argmax(f[0] > 128)) // 8 for f in frames]  # the agent's cell per frame
    assert bright == [0, 1, 2, 3, 4, 5]
