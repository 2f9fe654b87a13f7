"""LunarLander in pure JAX on a port of Box2D 2.3's solver (see `physics`)."""

from envs.lander.lunar_lander import (
    LunarLander,
    LunarLanderContinuous,
    LunarLanderParams,
    LunarLanderState,
    heuristic,
)
from envs.lander.mars import MarsLander, MarsLanderContinuous, MarsLanderParams

__all__ = ["LunarLander", "LunarLanderContinuous", "LunarLanderParams", "LunarLanderState",
           "MarsLander", "MarsLanderContinuous", "MarsLanderParams", "heuristic"]
