"""Frames of env states and GIFs of episodes.

Each env says how it is drawn (`Env.make_renderer`); this module holds the two ways there are.
The landers draw themselves in JAX (`JaxRenderer` of `envs.lander.render`). The classic-control
envs are drawn by gymnasium's own renderer (`GymRenderer`: pygame, with its state set from
ours), so they look exactly like gymnasium's; that needs pygame (`pip install pygame-ce`, part
of the dev extras).
"""

from __future__ import annotations

import os
import tempfile

import numpy as np

class GymRenderer:
    """Frames of a classic-control env drawn by gymnasium's own renderer (pygame), with its
    state set from ours: `GymRenderer(gym_id, to_gym_state)(state, action)`. An env's
    `make_renderer` builds one with its own state map; gymnasium is opened on the first frame.
    `set_action(unwrapped, action)`, where given, shows the action too (Pendulum's torque)."""

    def __init__(self, gym_id: str, to_gym_state, set_action=None):
        self.gym_id, self.to_gym_state, self.set_action = gym_id, to_gym_state, set_action
        self._gym = None

    def _open(self):
        # Off-screen, quietly: no window, no audio device, no banner.
        for var, value in (("SDL_VIDEODRIVER", "dummy"), ("SDL_AUDIODRIVER", "dummy"),
                           ("PYGAME_HIDE_SUPPORT_PROMPT", "1")):
            os.environ.setdefault(var, value)
        try:
            import pygame  # noqa: F401
        except ImportError as e:
            raise RuntimeError(f"drawing {self.gym_id} needs pygame: pip install pygame-ce") from e
        import gymnasium as gym

        self._gym = gym.make(self.gym_id, render_mode="rgb_array")
        self._gym.reset(seed=0)

    def __call__(self, state, action=None) -> np.ndarray:
        if self._gym is None:
            self._open()
        u = self._gym.unwrapped
        u.state = self.to_gym_state(state)
        if self.set_action is not None and action is not None:
            self.set_action(u, action)
        return np.asarray(self._gym.render())

    def close(self):
        if self._gym is not None:
            self._gym.close()


class JaxRenderer:
    """Frames drawn in JAX by `draw(state, action) -> (H, W, 3) uint8`, jitted once."""

    def __init__(self, draw):
        import jax

        self._frame = jax.jit(draw)

    def __call__(self, state, action=None) -> np.ndarray:
        return np.asarray(self._frame(state, action))

    def close(self):
        pass


def can_render(env, params=None) -> bool:
    """Whether `env` (an Env or a registered id) draws itself (`Env.make_renderer`)."""
    env, params = _env_and_params(env, params)
    return env.make_renderer(params) is not None


def Renderer(env, params=None):
    """The renderer of `env` (an Env or a registered id) under `params`:
    `r(state, action=None) -> (H, W, 3) uint8` for one unbatched state; a one-line ValueError
    for an env that does not draw itself."""
    env, params = _env_and_params(env, params)
    renderer = env.make_renderer(params)
    if renderer is None:
        import envs

        drawn = [i for i in envs.list_envs() if _draws(i)]
        raise ValueError(f"{env.id} does not render; these do: {', '.join(drawn)}")
    return renderer


def _draws(env_id: str) -> bool:
    import envs

    try:
        env, params = envs.make(env_id)
    except Exception:  # an optional dependency missing (brax): it does not render here
        return False
    return env.make_renderer(params) is not None


def _env_and_params(env, params):
    if isinstance(env, str):
        import envs

        env, default = envs.make(env)
        params = default if params is None else params
    return env, env.default_params if params is None else params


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
