"""REINFORCE: Monte-Carlo policy gradient (Williams 1992), with an optional baseline.

Every update rolls out `rollout_len` steps in `num_envs` envs, computes each step's discounted
return-to-go inside its episode, and takes one gradient step on -E[log pi(a|s) (G - b)]. Only
steps whose episode ends inside the rollout carry a complete Monte-Carlo return; the steps of an
episode still running when the rollout stops are masked out of the loss (their returns would be
truncated, i.e. biased).

Which episodes count. By default the envs run on across updates and every episode that fits
inside one window counts. That keeps most of the steps, but weighs against long episodes: one of
length l fits with a chance of about (rollout_len - l) / rollout_len, and one longer than the
window never does (on LunarLander with 500-step windows, an episode that hovers to the 1,000-step
limit never counts). `episodic` removes that bias: every env is reset at the start of each
rollout, and the episodes that count are those that start in its first `rollout_len - limit + 1`
steps, where `limit` is the env's episode limit. Each of them must end inside the window, and
which of them count depends only on when they start, never on how long they last. At
`rollout_len == limit` that is each env's first episode, the textbook batch of whole episodes; a
longer window loses fewer of its steps (those after the last counted episode ends). Measured
(CPU, 2 seeds): on LunarLander-v3 the biased windows learn faster (the
short episodes they keep are the landings and crashes); on MarsLander-v0, where agents learn to
hover to the limit, episodic batches landed 21 of 50 in one seed, 2,000-step windows run on 8.

Baselines: "value" (a learned V(s), trained on the same returns), "mean" (the batch mean return)
or "none". `normalize_returns` standardises the advantages per batch.

Episodes cut by the env's time limit (truncated, not terminated) have no complete return: with
the value baseline their return is bootstrapped from V(s) of the observation at the cut (each
step's return is its rewards to the cut plus gamma^k V(s_cut)); without one, their steps are
left out of the loss. `normalize_obs` and `normalize_rewards` as in A2C.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp

from jaxrl import losses
from jaxrl.agents.common import (
    ActorCritic,
    apply_gradients,
    learning_rate,
    num_updates_for,
    optimizer_fn,
)
from jaxrl.agents.on_policy import OnPolicyOptions, init_state, normalize_rewards
from jaxrl.algorithm import Algorithm, field, make_algorithm
from jaxrl.rollout import EnvCarry, Transition, episode_metrics, rollout, vec_env_for

BASELINES = ("value", "mean", "none")


@dataclasses.dataclass(frozen=True)
class ReinforceConfig(OnPolicyOptions):
    num_envs: int = field(16, "parallel environments")
    rollout_len: int = field(0, "env steps per env between updates (0: the env's episode "
                                "limit, and at least 500 when not episodic)")
    episodic: bool = field(False, "reset the envs before each rollout and learn from the episodes "
                                 "sure to end inside it (else envs run on across updates)")
    baseline: str = field("value", "baseline: value, mean or none")
    normalize_returns: bool = field(True, "standardise the advantages per batch")
    hidden: tuple[int, ...] = field((64, 64), "hidden layer widths")
    activation: str = field("tanh", "activation: tanh, relu, elu, gelu or silu")
    normalize_obs: bool = field(False, "standardise observations by running statistics")
    anneal_lr: bool = field(False, "decay the learning rate linearly to 0 over the run")
    lr: float = field(3e-3, "learning rate", low=0.0, low_open=True)
    gamma: float = field(0.99, "discount factor", low=0.0, low_open=True, high=1.0)
    ent_coef: float = field(0.0, "entropy bonus coefficient", low=0.0)
    vf_coef: float = field(0.5, "value loss coefficient (baseline=value)", low=0.0)
    max_grad_norm: float = field(1.0, "gradient-norm clip (see grad_clip)", low=0.0,
                                 low_open=True)
    zero_means_unset: ClassVar[tuple[str, ...]] = ("rollout_len",)  # 0: the episode limit


def monte_carlo_returns(traj: Transition, gamma, bootstrap=None):
    """(returns [T, N], complete [T, N], cut [T, N]): discounted return-to-go within each
    episode; whether the step's episode ends inside the rollout; and whether that end is a
    time-limit cut (truncated, not terminated). `bootstrap` [T, N], V(next_obs): added as
    gamma V at each cut, so that a cut episode's returns continue past it."""
    done = (traj.terminated | traj.truncated).astype(jnp.float32)
    cut_here = traj.truncated & ~traj.terminated
    reward = traj.reward
    if bootstrap is not None:
        reward = reward + gamma * cut_here * bootstrap
    returns = losses.discounted_returns(reward, gamma * (1.0 - done), jnp.zeros_like(done[0]))

    def closing_end(later, xs):  # (seen an end, that end is a cut), carried back in time
        d, c = xs
        now = (jnp.maximum(d, later[0]), jnp.where(d > 0, c, later[1]))
        return now, now

    zeros = jnp.zeros_like(done[0])
    _, (complete, cut) = jax.lax.scan(closing_end, (zeros, zeros),
                                      (done, cut_here.astype(jnp.float32)), reverse=True)
    return returns, complete.astype(bool), cut.astype(bool)


def episode_starts(traj: Transition):
    """[T, N] int: the step at which each step's episode began in this rollout."""
    done = traj.terminated | traj.truncated
    t = jnp.arange(done.shape[0])[:, None]
    began = jnp.concatenate([jnp.ones_like(done[:1]), done[:-1]], axis=0)  # a new episode at t
    return jax.lax.cummax(jnp.where(began, t, 0), axis=0)


def reinforce_loss(ac, params, traj, returns, mask, hp, baseline, normalize, key=None):
    dist = ac.dist(params, traj.obs)
    log_prob = dist.log_prob(traj.action)
    metrics = {}
    if baseline == "value":
        values = ac.values(params, traj.obs)
        adv = returns - jax.lax.stop_gradient(values)
        vl = losses.value_loss(values, returns, mask)
        metrics["value_loss"] = vl
    elif baseline == "mean":
        adv = returns - losses.masked_mean(returns, mask)
        vl = 0.0
    else:
        adv, vl = returns, 0.0
    if normalize:
        adv = losses.normalize(adv, mask)
    pg = losses.policy_gradient_loss(log_prob, adv, mask)
    ent = -losses.entropy_loss(dist.entropy(key), mask)
    loss = pg + hp["vf_coef"] * vl - hp["ent_coef"] * ent
    metrics.update(loss=loss, policy_loss=pg, entropy=ent, used_fraction=jnp.mean(mask))
    return loss, metrics


def make(env, env_params, config: ReinforceConfig = ReinforceConfig(),
         total_steps: int | None = None) -> Algorithm:
    if config.baseline not in BASELINES:
        raise ValueError(f"unknown baseline {config.baseline!r}; choose one of {BASELINES}")
    limit = getattr(env_params, "max_steps_in_episode", None)
    limit = None if limit is None else int(limit)
    rollout_len = config.rollout_len or (limit if config.episodic else max(limit or 0, 500))
    if config.episodic and limit is None:
        raise ValueError("episodic REINFORCE needs the env's episode limit (max_steps_in_episode)")
    if config.episodic and rollout_len < limit:
        raise ValueError(f"episodic REINFORCE needs rollout_len >= the episode limit ({limit}), "
                         f"got {rollout_len}: a longer episode could never count "
                         "(--rollout-len 0 takes the limit)")
    latest_start = rollout_len - limit if config.episodic else None
    vec_env = vec_env_for(env, env_params, config.num_envs)
    ac = ActorCritic.for_config(vec_env, config)
    num_updates = num_updates_for(total_steps, config.num_envs * rollout_len)

    tx = optimizer_fn(config, "adam")

    def init(key, hp=None):
        return init_state(ac, vec_env, tx, config, key, hp)

    def update(state):
        key, k_roll = jax.random.split(state.key)
        policy = lambda k, obs: ac.sample(state.params, k, obs)  # noqa: E731
        env_start = state.env
        if config.episodic:
            k_reset, k_roll = jax.random.split(k_roll)
            obs, env_state = vec_env.reset(k_reset)
            env_start = EnvCarry(env_state, obs)
        env_carry, traj = rollout(vec_env, policy, env_start, k_roll, rollout_len, ac.to_env)
        # identity unless normalize_rewards
        reward_norm, traj = normalize_rewards(state.reward_norm, traj, state.hp["gamma"])
        params = ac.update_obs_norm(state.params, traj.obs)  # identity unless normalize_obs
        value_baseline = config.baseline == "value"
        bootstrap = ac.values(params, traj.next_obs) if value_baseline else None
        returns, mask, cut = monte_carlo_returns(traj, state.hp["gamma"], bootstrap)
        if not value_baseline:  # nothing to continue a cut episode's return with
            mask = mask & ~cut
        if config.episodic:  # only episodes sure to end in the window: their length picks none
            counted = episode_starts(traj) <= latest_start
            mask = mask & counted
            traj = traj.replace(episode_done=traj.episode_done & counted)
        if vec_env.masks_steps:  # a batch env's reset step (Atari) is no transition of the game
            mask = mask & traj.valid
        _, k_ent = jax.random.split(jax.random.fold_in(k_roll, 1))
        grads, metrics = jax.grad(reinforce_loss, argnums=1, has_aux=True)(
            ac, params, traj, returns, mask, state.hp, config.baseline,
            config.normalize_returns, k_ent,
        )
        lr = learning_rate(state.hp["lr"], state.updates, num_updates, config.anneal_lr)
        params, opt_state = apply_gradients(tx(state.hp), grads, state.opt_state, params, lr)
        metrics.update(episode_metrics(traj))
        state = state.replace(
            params=params, opt_state=opt_state, env=env_carry, key=key, updates=state.updates + 1,
            reward_norm=reward_norm,
        )
        return state, metrics

    return make_algorithm("reinforce", config, vec_env, init=init, update=update,
                          act=ac.act, policy_params=lambda state: state.params,
                          steps_per_update=config.num_envs * rollout_len)
