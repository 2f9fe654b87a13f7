"""Atari through ale-py's `AtariVectorEnv` and its XLA interface, stepped inside the jitted loop.

ale-py runs `num_envs` emulators on its own C++ threads; `AtariVectorEnv.xla()` exposes reset and
step as XLA custom calls (CPU and CUDA targets), so a `lax.scan` over training updates steps the
emulators without leaving the compiled program. This is a *batch-level* env: one emulator pool
with a handle, not a pure per-env function, so it cannot be vmapped over seeds. It has the
interface of `envs.core.BatchEnv` (`reset(key)`, `step(key, state, action)`, `obs_shape`,
`action_dim`, ...), and every agent built on that runs on it unchanged, one seed per process.

Preprocessing is ale-py's (Machado et al. 2018 / the Nature DQN protocol): frame skip 4 with a
max over the last two frames, 84x84 grayscale, a stack of the last 4 frames, up to 30 no-op
starts, FIRE on reset where the game needs it, sticky actions as an option (0.25 in Machado et
al.). Observations are channel-first uint8 [num_envs, 4, 84, 84].

Episodes and learning signals:
- `terminated` is what the learner sees: with `terminal_on_life_loss` (the default, ale-py's
  `life_loss_info=True`) every lost life ends a learning episode, but the game goes on — only
  game over (or the 108k-frame limit, `truncated`) resets the emulator. (ale-py's
  `episodic_life=True` would instead reset the whole game at each life loss; we never use it.)
- The reward the learner sees is clipped to its sign when `clip_rewards`; the episode statistics
  (`info["episode_return"]`) score the *raw* game reward, from reset to game over.
- ale-py resets on the step *after* an episode ends (gymnasium's NEXT_STEP autoreset): that step
  ignores its action, returns the new episode's first observation and reward 0. It is not a
  transition of the game, so `info["valid"]` is False on it and the agents mask it out of their
  replay and losses. The observation returned on the terminal step is the final one, so
  `info["final_obs"]` is simply the returned observation.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from envs.core import BatchEnv, Box, Discrete
from envs.wrappers import count_episode

FRAME_STACK, FRAME_SIZE = 4, 84
FRAME_SKIP = 4


def is_atari(env_id: str) -> bool:
    """Atari ids are gymnasium's: 'ALE/Pong-v5', 'ALE/Breakout-v5', ..."""
    return env_id.startswith("ALE/")


@struct.dataclass
class AtariParams:
    """The few numbers the trainer asks an env's params for (the emulator holds the rest)."""

    max_steps_in_episode: int = 108_000 // FRAME_SKIP  # agent steps: 108k frames, 30 minutes


# The options of `AtariVecEnv` a run may set (`--env-param NAME=VALUE`).
OPTIONS = ("sticky", "terminal_on_life_loss", "clip_rewards", "noop_max", "num_threads",
           "max_episode_frames")


def make(env_id: str, num_envs: int, **options) -> tuple[AtariVecEnv, AtariParams]:
    """An Atari pool and its params; an unknown option is a one-line ValueError."""
    unknown = [k for k in options if k not in OPTIONS]
    if unknown:
        raise ValueError(f"unknown param {unknown[0]!r} for {env_id}; valid params: "
                         f"{', '.join(OPTIONS)}")
    env = AtariVecEnv(env_id, num_envs, **options)
    return env, AtariParams(env.max_episode_frames // FRAME_SKIP)


def _require_ale():
    try:
        import ale_py  # noqa: F401
        from ale_py.vector_env import AtariVectorEnv
    except ImportError as e:  # pragma: no cover - exercised where ale-py is missing
        raise ImportError("Atari needs ale-py (>= 0.11, ROMs included) and chex: "
                          "pip install 'ale-py>=0.11' chex") from e
    return AtariVectorEnv


def game_name(env_id: str) -> str:
    """'ALE/Pong-v5', 'Pong-v5', 'PongNoFrameskip-v4', 'Pong' or 'pong' -> ale-py's 'pong'."""
    name = env_id.split("/")[-1].split("-")[0].replace("NoFrameskip", "")
    out = "".join("_" + c.lower() if c.isupper() and i else c.lower() for i, c in enumerate(name))
    return out.replace("__", "_")


@struct.dataclass
class AtariState:
    handle: jax.Array  # uint8[8]: ale-py's pointer to the emulator pool (threaded through XLA)
    episode_return: jax.Array  # [N] raw game reward since the last reset
    episode_length: jax.Array  # [N] agent steps since the last reset
    frame: jax.Array  # [N] ale-py's episode_frame_number at the last step
    done: jax.Array  # [N] the last step ended the game: the next step is ale-py's reset step


class AtariVecEnv(BatchEnv):
    """`num_envs` Atari games stepped together through ale-py's XLA custom calls (a batch env
    with host state: one seed per process)."""

    masks_steps = True  # info["valid"] marks the steps that are transitions of the game
    eval_epsilon = 0.05  # the Atari protocol (Mnih et al. 2015) evaluates epsilon-greedily
    trains_with = ("dqn", "a2c", "reinforce")
    kind = "Atari"

    def __init__(self, env_id: str = "ALE/Pong-v5", num_envs: int = 8, *, sticky: float = 0.0,
                 terminal_on_life_loss: bool = True, clip_rewards: bool = True,
                 noop_max: int = 30, num_threads: int = 0, max_episode_frames: int = 108_000):
        AtariVectorEnv = _require_ale()
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.id = env_id
        self.game = game_name(env_id)
        self.num_envs = num_envs
        self.clip_rewards = clip_rewards
        self.max_episode_frames = max_episode_frames
        if not 0.0 <= sticky < 1.0:
            raise ValueError(f"sticky must be in [0, 1), got {sticky}")
        try:
            self.ale = AtariVectorEnv(
                self.game, num_envs, num_threads=num_threads, frameskip=FRAME_SKIP, maxpool=True,
                img_height=FRAME_SIZE, img_width=FRAME_SIZE, grayscale=True,
                stack_num=FRAME_STACK, noop_max=noop_max, repeat_action_probability=sticky,
                episodic_life=False, life_loss_info=terminal_on_life_loss,
                reward_clipping=False, use_fire_reset=True,
                max_num_frames_per_episode=max_episode_frames, autoreset_mode="NextStep")
        except Exception as e:  # ale-py raises RuntimeError / ValueError with long texts
            raise ValueError(f"cannot make Atari game {self.game!r} from {env_id!r}: "
                             f"{str(e).splitlines()[0] if str(e) else type(e).__name__}") from e
        self._handle, self._reset, self._step = self.ale.xla()
        self.action_space = Discrete(int(self.ale.single_action_space.n))
        self.observation_space = Box(0, 255, (FRAME_STACK, FRAME_SIZE, FRAME_SIZE), jnp.uint8)

    def reset(self, key):
        """Reset every game, seeded from `key`: (obs [N, 4, 84, 84] uint8, state)."""
        seeds = jax.random.randint(key, (self.num_envs,), 0, 2**31 - 1, jnp.int32)
        handle, (obs, info) = self._reset(self._handle, seed=seeds)
        zeros = jnp.zeros(self.num_envs, jnp.int32)
        state = AtariState(handle, jnp.zeros(self.num_envs, jnp.float32), zeros,
                           info["episode_frame_number"], jnp.zeros(self.num_envs, bool))
        return obs, state

    def step(self, key, state: AtariState, action):
        """One agent step (4 frames) of every game; the env contract's six outputs."""
        del key  # the emulators draw their own randomness (no-op starts, sticky actions)
        handle, (obs, reward, term, trunc, info) = self._step(
            state.handle, action.astype(jnp.int32))
        raw = reward.astype(jnp.float32)
        # False on ale-py's reset step after a finished game (and, should game over ever be
        # missed below, wherever the frame counter restarts).
        valid = ~(state.done | (info["episode_frame_number"] < state.frame))
        # A game is over when the emulator resets on the next step: ale-py signals it only on
        # that step (the frame counter restarts); with life-loss terminals `term` alone cannot
        # tell a lost life from game over, so lives decide: no lives left, or a truncation.
        game_over = valid & (trunc | (term & (info["lives"] == 0)))
        ep_return, ep_length, next_return, next_length = count_episode(
            state.episode_return, state.episode_length, raw, game_over, valid)
        new_state = AtariState(handle, next_return, next_length, info["episode_frame_number"],
                               game_over)
        out_info = {
            "final_obs": obs,
            "valid": valid,
            "episode_done": game_over,
            "episode_return": ep_return,
            "episode_length": ep_length,
            "lives": info["lives"],
            "raw_reward": raw,
        }
        learn_reward = jnp.sign(raw) if self.clip_rewards else raw
        return obs, new_state, learn_reward, term & valid, trunc & valid, out_info

    def sample_actions(self, key):
        return jax.random.randint(key, (self.num_envs,), 0, self.action_dim, jnp.int32)
    def close(self):
        self.ale.close()
