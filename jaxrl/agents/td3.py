"""TD3 (Fujimoto et al. 2018): DDPG with twin critics (targets take their minimum), target
policy smoothing (clipped Gaussian noise on the target action) and a delayed actor (the actor
and all targets move every `policy_delay` critic steps). It is DDPG's machinery
(`jaxrl/agents/ddpg.py`) with those three options on; only the defaults live here.
"""

from __future__ import annotations

import dataclasses

from jaxrl.agents import ddpg
from jaxrl.algorithm import Algorithm, field


@dataclasses.dataclass(frozen=True)
class TD3Config(ddpg.DDPGConfig):
    twin_critics: bool = field(True, "two critics; targets take their minimum")
    policy_delay: int = field(2, "critic steps per actor and target update")
    target_noise: float = field(0.2, "std of the target action's smoothing noise, fraction of "
                                "the half range", low=0.0)
    target_noise_clip: float = field(0.5, "clip of the smoothing noise, fraction of the half range")


def make(env, env_params, config: TD3Config = TD3Config(), total_steps: int | None = None
         ) -> Algorithm:
    algo = ddpg.make(env, env_params, config, total_steps)
    return dataclasses.replace(algo, name="td3")
