"""A3C emulated: K actor-learners with their own (stale) parameter copies, inside one jitted scan.

Asynchronous advantage actor-critic (Mnih et al. 2016, Algorithm S3) runs K threads; each one
copies the global parameters, rolls out t_max steps, computes an n-step actor-critic gradient
on its copy and applies it to the global parameters, while the others keep pushing. Here that
is emulated deterministically on one device. Each `update` is one round:

1. every actor (vmapped) rolls out `t_max` steps in its own `envs_per_actor` envs with its own
   parameter copy and computes its gradient on that copy (A2C's loss, `jaxrl.agents.a2c`);
2. an arrival order is drawn at random; a `lax.scan` applies the K gradients to the global
   parameters one after another in that order (shared optimizer statistics, A3C's shared
   RMSProp, or per-actor statistics);
3. an actor pulls the global parameters only after its own push (`pull_timing="after_push"`,
   as the threads do), or all actors pull at the end of the round (`"end_of_round"`), and with
   `pull_every=d` only after every d-th of its pushes (more staleness, to study it).

Staleness of a push = global updates applied between the actor's pull and its push; its mean
and max per round are logged. Expected values with d = 1: with "after_push", K-1 (every other
actor pushes once between an actor's pull and its next push, whatever the order); with
"end_of_round", (K-1)/2 (the j-th arrival is j updates stale). With K = 1 A3C performs exactly
the updates of A2C with the same optimizer. A2C is the synchronous baseline: one averaged
gradient per round, no staleness.

Step size. A round of K pushes moves the parameters K optimizer steps where A2C takes one on the
same K n samples: with `scale_lr` (the default) each push steps lr / K, so that a round moves the
parameters about as far as A2C's step (exactly as far with SGD and no staleness); without it each
push steps the full lr, as the paper's threads do. Advantages are not standardised by default
(the paper has no such step; over one push's few correlated samples it makes half of every push
negative). With `normalize_obs` the actors share the global running statistics: each actor
folds its rollout's observations into its copy before its gradient, and into the global
statistics at its push. With `normalize_rewards` each actor keeps its own envs' statistics.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from jaxrl.agents.common import (
    ActorCritic,
    apply_gradients,
    learning_rate,
    num_updates_for,
    optimizer_fn,
)
from jaxrl.agents.on_policy import (
    OnPolicyOptions,
    actor_critic_loss,
    advantages,
    normalize_rewards,
    reward_norm_init,
)
from jaxrl.algorithm import Algorithm, field, hyperparams, make_algorithm
from jaxrl.rollout import (
    ORDER_METRICS,
    EnvCarry,
    VecEnv,
    compose_episode_order,
    episode_metrics,
    rollout,
)

PULL_TIMINGS = ("after_push", "end_of_round")


@dataclasses.dataclass(frozen=True)
class A3CConfig(OnPolicyOptions):
    num_actors: int = field(8, "actor-learners K, each with its own parameter copy and envs")
    envs_per_actor: int = field(4, "envs of each actor")
    t_max: int = field(5, "env steps per actor between pushes (n of the n-step return)")
    pull_every: int = field(1, "an actor pulls the global parameters after every d-th push")
    pull_timing: str = field("after_push", "after_push (as threads do) or end_of_round")
    shared_optimizer: bool = field(True, "one set of optimizer statistics for all actors")
    optimizer: str = field("rmsprop", "adam, rmsprop or sgd")
    hidden: tuple[int, ...] = field((64, 64), "hidden layer widths of both networks")
    activation: str = field("tanh", "activation: tanh, relu, elu, gelu or silu")
    normalize_obs: bool = field(False, "standardise observations by running statistics")
    scale_lr: bool = field(True, "each push steps lr / num_actors, so that a round moves the "
                                 "parameters about as far as one A2C step (off: lr per push)")
    normalize_advantages: bool = field(False, "standardise advantages per actor batch")
    lr: float = field(7e-4, "learning rate", low=0.0, low_open=True)
    anneal_lr: bool = field(False, "decay the learning rate linearly to 0 over the run's pushes")
    gamma: float = field(0.99, "discount factor", low=0.0, low_open=True, high=1.0)
    reward_scale: float = field(1.0, "rewards are multiplied by this in the loss",
                                low=0.0, low_open=True)
    gae_lambda: float = field(1.0, "GAE lambda (1.0 = the paper's n-step returns)",
                              low=0.0, high=1.0)
    ent_coef: float = field(0.01, "entropy bonus coefficient", low=0.0)
    vf_coef: float = field(0.5, "value loss coefficient", low=0.0)
    max_grad_norm: float = field(0.5, "gradient-norm clip of each push (see grad_clip)",
                                 low=0.0, low_open=True)


@struct.dataclass
class A3CState:
    params: dict  # the global parameters
    opt_state: object  # shared, or [K, ...] per actor
    local_params: dict  # [K, ...] each actor's (stale) copy
    env: EnvCarry  # [K, envs_per_actor, ...]
    actor_keys: jax.Array  # [K]
    key: jax.Array  # draws the arrival orders
    hp: dict
    updates: jax.Array  # rounds done
    version: jax.Array  # global pushes applied so far
    pulled_version: jax.Array  # [K] global version each actor's copy was pulled at
    pushes: jax.Array  # [K] pushes each actor has made
    reward_norm: dict | None = None  # [K] each actor's reward normaliser (normalize_rewards)


def actor_keys(key, num_actors: int):
    """Actor k's key; actor k is initialised exactly as `a2c.make(...).init(actor_keys[k])`."""
    return jax.random.split(key, num_actors)


def make(env, env_params, config: A3CConfig = A3CConfig(), total_steps: int | None = None
         ) -> Algorithm:
    if config.pull_timing not in PULL_TIMINGS:
        raise ValueError(f"unknown pull_timing {config.pull_timing!r}; choose one of "
                         f"{', '.join(PULL_TIMINGS)}")
    vec_env = VecEnv(env, env_params, config.envs_per_actor)
    ac = ActorCritic.for_config(vec_env, config)
    K = config.num_actors
    lr_scale = 1.0 / K if config.scale_lr else 1.0
    # The paper anneals the rate over the global step counter: here, the pushes of the run.
    num_rounds = num_updates_for(total_steps, K * config.envs_per_actor * config.t_max)
    num_pushes = None if num_rounds is None else num_rounds * K

    tx = optimizer_fn(config)

    def init(key, hp=None):
        hp = hyperparams(config) if hp is None else hp
        keys = actor_keys(key, K)
        # The same three-way split as A2C's init, per actor.
        splits = jax.vmap(lambda k: jax.random.split(k, 3))(keys)  # [K, 3]
        k_net, k_env, k_rng = splits[:, 0], splits[:, 1], splits[:, 2]
        params = ac.init(k_net[0])  # every copy starts equal to the global parameters
        obs, env_state = jax.vmap(vec_env.reset)(k_env)
        local = jax.tree.map(lambda x: jnp.broadcast_to(x, (K, *x.shape)), params)
        opt_state = tx(hp).init(params)
        if not config.shared_optimizer:
            opt_state = jax.tree.map(lambda x: jnp.broadcast_to(x, (K, *x.shape)), opt_state)
        return A3CState(
            params=params, opt_state=opt_state, local_params=local,
            env=EnvCarry(env_state, obs), actor_keys=k_rng,
            key=jax.random.fold_in(key, 1 << 20), hp=hp, updates=jnp.int32(0),
            version=jnp.int32(0), pulled_version=jnp.zeros(K, jnp.int32),
            pushes=jnp.zeros(K, jnp.int32),
            reward_norm=jax.tree.map(lambda x: jnp.broadcast_to(x, (K, *x.shape)),
                                     reward_norm_init(config.envs_per_actor))
            if config.normalize_rewards else None,
        )

    def actor_gradient(local_params, env_carry, key, reward_norm, hp):
        """One actor's rollout and gradient on its own copy (exactly A2C's update, unapplied).
        Returns (grads, env carry, key, reward normaliser, the rollout's obs, metrics)."""
        key, k_roll = jax.random.split(key)
        _, k_ent = jax.random.split(jax.random.fold_in(k_roll, 1))
        policy = lambda k, obs: ac.sample(local_params, k, obs)  # noqa: E731
        env_carry, traj = rollout(vec_env, policy, env_carry, k_roll, config.t_max, ac.to_env)
        reward_norm, traj = normalize_rewards(reward_norm, traj, hp["gamma"])  # or identity
        local_params = ac.update_obs_norm(local_params, traj.obs)  # identity unless normalize_obs
        adv, targets = advantages(ac, local_params, traj, hp)
        grads, metrics = jax.grad(actor_critic_loss, argnums=1, has_aux=True)(
            ac, local_params, traj, adv, targets, hp, config.normalize_advantages, None, k_ent
        )
        obs = traj.obs if config.normalize_obs else None
        return grads, env_carry, key, reward_norm, obs, {**metrics, **episode_metrics(traj)}

    def pull(state_tuple, i, allowed):
        """Actor i copies the global parameters (where `allowed`)."""
        params, local, pulled_version, version = state_tuple
        local = jax.tree.map(
            lambda l, g: l.at[i].set(jnp.where(allowed, g, l[i])), local, params
        )
        pulled_version = pulled_version.at[i].set(
            jnp.where(allowed, version, pulled_version[i])
        )
        return local, pulled_version

    def update(state: A3CState):
        hp = state.hp
        if K == 1:  # no batch axis at all: then K = 1 is A2C bit for bit, not just to rounding
            first = lambda tree: jax.tree.map(lambda x: x[0], tree)  # noqa: E731
            out = actor_gradient(first(state.local_params), first(state.env),
                                 state.actor_keys[0], first(state.reward_norm), hp)
            grads, env_carry, keys, reward_norm, obs, metrics = jax.tree.map(
                lambda x: x[None], out)
        else:
            grads, env_carry, keys, reward_norm, obs, metrics = jax.vmap(
                actor_gradient, in_axes=(0, 0, 0, 0, None)
            )(state.local_params, state.env, state.actor_keys, state.reward_norm, hp)
        key, k_order = jax.random.split(state.key)
        order = jax.random.permutation(k_order, K)

        def push(carry, i):
            params, opt_state, local, pulled_version, pushes, version = carry
            staleness = version - pulled_version[i]
            g = jax.tree.map(lambda x: x[i], grads)
            if obs is not None:  # the actor's observations join the global statistics
                params = ac.update_obs_norm(params, obs[i])
            lr = learning_rate(hp["lr"], version, num_pushes, config.anneal_lr) * lr_scale
            if config.shared_optimizer:
                params, opt_state = apply_gradients(tx(hp), g, opt_state, params, lr)
            else:
                own = jax.tree.map(lambda x: x[i], opt_state)
                params, own = apply_gradients(tx(hp), g, own, params, lr)
                opt_state = jax.tree.map(lambda x, o: x.at[i].set(o), opt_state, own)
            version = version + 1
            pushes = pushes.at[i].add(1)
            if config.pull_timing == "after_push":
                allowed = pushes[i] % config.pull_every == 0
                local, pulled_version = pull((params, local, pulled_version, version), i,
                                             allowed)
            lr = jnp.asarray(lr, jnp.float32)
            return (params, opt_state, local, pulled_version, pushes, version), (staleness, lr)

        carry = (state.params, state.opt_state, state.local_params, state.pulled_version,
                 state.pushes, state.version)
        carry, (staleness, lrs) = jax.lax.scan(push, carry, order)
        params, opt_state, local, pulled_version, pushes, version = carry
        if config.pull_timing == "end_of_round":
            allowed = pushes % config.pull_every == 0
            local = jax.tree.map(
                lambda l, g: jnp.where(
                    allowed.reshape((K,) + (1,) * (l.ndim - 1)), g[None], l), local, params
            )
            pulled_version = jnp.where(allowed, version, pulled_version)

        summed = {k: jnp.sum(metrics[k])
                  for k in ("episodes", "return_sum", "length_sum", "successes")}
        # Episodes of one round are ordered by actor, then as each actor's rollout ranks them.
        ordered = dict(zip(ORDER_METRICS, compose_episode_order(
            metrics["episodes"], *(metrics[k] for k in ORDER_METRICS))))
        averaged = {k: jnp.mean(v) for k, v in metrics.items() if k not in summed | ordered}
        staleness = staleness.astype(jnp.float32)
        out = {**averaged, **summed, **ordered, "staleness_mean": jnp.mean(staleness),
               "staleness_max": jnp.max(staleness), "lr": lrs[-1]}
        state = state.replace(
            params=params, opt_state=opt_state, local_params=local, env=env_carry,
            actor_keys=keys, key=key, updates=state.updates + 1, version=version,
            pulled_version=pulled_version, pushes=pushes, reward_norm=reward_norm,
        )
        return state, out

    return make_algorithm("a3c", config, vec_env, init=init, update=update, act=ac.act,
                          policy_params=lambda state: state.params,
                          steps_per_update=K * config.envs_per_actor * config.t_max)
