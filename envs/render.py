"""Frames of env states and GIFs of episodes.

The landers draw themselves in JAX (`envs.lander.render`). The classic-control envs are drawn by
gymnasium's own renderer (pygame), with its state set from ours, so they look exactly like
gymnasium's; that needs pygame (`pip install pygame-ce`, part of the dev extras).
"""

from __future__ import annotations

import os
import tempfile

import numpy as np

LANDERS = ("LunarLander-v3", "LunarLanderContinuous-v3", "MarsLander-v0", "MarsLanderContinuous-v0")

# Our state -> gymnasium's `unwrapped.state`.
CLASSIC_STATE = {
    "CartPole-v1": lambda s: np.array([s.x, s.x_dot, s.theta, s.theta_dot], np.float64),
    "Acrobot-v1": lambda s: np.array([s.theta1, s.theta2, s.dtheta1, s.dtheta2], np.float64),
    "MountainCar-v0": lambda s: np.array([s.position, s.velocity], np.float64),
    "MountainCarContinuous-v0": lambda s: np.array([s.position, s.velocity], np.float32),
    "Pendulum-v1": lambda s: np.array([s.theta, s.theta_dot], np.float64),
}


def can_render(env_id: str) -> bool:
    return env_id in LANDERS or env_id in CLASSIC_STATE


class Renderer:
    """`Renderer(env_id, params)(state, action) -> (H, W, 3) uint8` for one (unbatched) state."""

    def __init__(self, env_id: str, params):
        if not can_render(env_id):
            raise ValueError(f"{env_id} does not render; these do: "
                             f"{', '.join([*CLASSIC_STATE, *LANDERS])}")
        self.env_id, self.params = env_id, params
        if env_id in LANDERS:
            import jax

            from envs.lander import render

            self._frame = jax.jit(lambda s, a: render.render(s, params, a))
        else:
            # Off-screen, quietly: no window, no audio device, no banner.
            for var, value in (("SDL_VIDEODRIVER", "dummy"), ("SDL_AUDIODRIVER", "dummy"),
                               ("PYGAME_HIDE_SUPPORT_PROMPT", "1")):
                os.environ.setdefault(var, value)
            try:
                import pygame  # noqa: F401
            except ImportError as e:
                raise RuntimeError(f"drawing {env_id} needs pygame: pip install pygame-ce") from e
            import gymnasium as gym

            self._gym = gym.make(env_id, render_mode="rgb_array")
            self._gym.reset(seed=0)

    def __call__(self, state, action=None) -> np.ndarray:
        if self.env_id in LANDERS:
            return np.asarray(self._frame(state, action))
        u = self._gym.unwrapped
        u.state = CLASSIC_STATE[self.env_id](state)
        if self.env_id == "Pendulum-v1" and action is not None:
            # The torque the env applies (it clips, as gymnasium's stores `last_u` clipped).
            torque = float(self.params.max_torque)
            u.last_u = float(np.clip(np.asarray(action).reshape(-1)[0], -torque, torque))
        return np.asarray(self._gym.render())

    def close(self):
        if hasattr(self, "_gym"):
            self._gym.close()


def save_gif(frames, path: str, fps: int = 30) -> str:
    """Write frames ((T, H, W, 3) uint8) to a GIF at `path`, atomically (no half-written files)."""
    from PIL import Image

    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3:
        raise ValueError(f"frames must be (T, H, W, 3), got {frames.shape}")
    images = [Image.fromarray(f) for f in frames]
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".gif", dir=directory)
    os.close(fd)
    try:
        images[0].save(tmp, save_all=True, append_images=images[1:],
                       duration=max(1, int(1000 / fps)), loop=0)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 would surprise the user
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise
    return path
