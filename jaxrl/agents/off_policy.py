"""What the replay agents with a continuous actor share (DDPG, TD3, SAC): one env step of every
env into the buffer, then `gradient_steps` learning steps once the buffer holds
`learning_starts` transitions."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxrl import replay
from jaxrl.agents.common import obs_norm_fold
from jaxrl.rollout import rollout


def collect(state, vec_env, policy, key, store_done: bool, normalize_obs: bool):
    """Step every env once with `policy(key, obs) -> (action, log_prob)`, add the transitions
    to `state.buffer` and (with `normalize_obs`) fold the observations into `state.obs_norm`
    before any learning from them. Returns (state, the one-step trajectory)."""
    env_carry, traj = rollout(vec_env, policy, state.env, key, 1)
    state = state.replace(buffer=replay.add(state.buffer, replay.transitions(traj,
                                                                             done=store_done)),
                          env=env_carry)
    if normalize_obs:
        state = state.replace(obs_norm=obs_norm_fold(state.obs_norm, traj.obs))
    return state, traj


def learn_steps(state, learn, key, gradient_steps: int, learning_starts: int,
                unroll: bool = False):
    """`gradient_steps` calls of `learn(state, (key, step)) -> (state, metrics)` in a scan
    (step: the global learning step, for delayed updates), their metrics averaged; none, and
    zero metrics, while the buffer holds fewer than `learning_starts` transitions."""
    keys = jax.random.split(key, gradient_steps)

    def train(state):
        steps = state.updates * gradient_steps + jnp.arange(gradient_steps)
        state, m = jax.lax.scan(learn, state, (keys, steps), unroll=unroll)
        return state, jax.tree.map(jnp.mean, m)

    def skip(state):
        shapes = jax.eval_shape(lambda s: learn(s, (keys[0], state.updates))[1], state)
        return state, jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)

    return jax.lax.cond(state.buffer.size >= learning_starts, train, skip, state)
