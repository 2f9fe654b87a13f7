"""DQN (Mnih et al. 2015) over many parallel envs, with double-DQN and dueling options.

Every update steps all `num_envs` envs once with an epsilon-greedy policy (epsilon decays
linearly over the first `exploration_fraction` of the run), stores the transitions, then takes
`gradient_steps` TD steps on minibatches drawn from the replay buffer once it holds
`learning_starts` transitions. The target network is copied every `target_update_period`
updates (or tracked with Polyak averaging when `tau` < 1). TD targets bootstrap from the final
observation on truncation and not on termination; with `n_step` > 1 they sum n rewards of
one env first (stopping where its episode ended). With `explore_mu` > 0 the exploration is
temporally extended (Dabney et al. 2021, "ez-greedy"): an exploratory action is held for a
heavy-tailed number of steps, so that runs of one action that plain epsilon-greedy almost never
makes (a lander left alone for the 25 steps it needs to fall asleep) reach the buffer.
With `prioritized` the minibatches are drawn by TD error (Schaul et al. 2016, proportional):
a new transition enters at the largest priority yet, a replayed one gets |TD error| + 1e-6,
and the loss weighs each item by the importance-sampling correction, its exponent annealed
from `priority_beta` to 1 over the run. The G minibatches of an update are drawn before its G
TD steps (as the uniform ones are), so a priority is read up to G - 1 steps stale. A batch
env's reset step (Atari's, stored at mask 0) gets priority 0: it is never drawn.
Deviations from the paper: Adam, not RMSProp; the replay buffer and all envs live on the device;
ez-greedy's durations are a discrete Pareto with the zeta distribution's tail (`explore_duration`).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from jaxrl import losses, replay
from jaxrl.agents.common import (
    apply_gradients,
    learning_rate,
    num_updates_for,
    optimizer_fn,
    prioritized_batch,
    replay_batch,
    replay_plan,
)
from jaxrl.algorithm import Algorithm, field, hyperparams, make_algorithm
from jaxrl.networks import NatureCNN, QNet
from jaxrl.rollout import EnvCarry, episode_metrics, rollout, vec_env_for


@dataclasses.dataclass(frozen=True)
class DQNConfig:
    num_envs: int = field(4, "parallel environments (each update steps every one once)")
    buffer_size: int = field(50_000, "replay capacity (transitions)")
    batch_size: int = field(128, "minibatch size")
    learning_starts: int = field(1_000, "transitions stored before learning starts")
    gradient_steps: int = field(1, "TD steps per update")
    target_update_period: int = field(100, "updates between target-network copies")
    hidden: tuple[int, ...] = field((64, 64), "hidden layer widths")
    activation: str = field("relu", "activation: tanh, relu, elu, gelu or silu")
    double: bool = field(True, "double DQN targets (van Hasselt et al. 2016)")
    dueling: bool = field(False, "dueling head (Wang et al. 2016)")
    layer_norm: bool = field(False, "LayerNorm before each hidden activation of the MLP (Gallici "
                                    "et al. 2024: keeps the TD targets from diverging)")
    loss: str = field("huber", "TD loss: huber or mse")
    prioritized: bool = field(False, "prioritized replay (Schaul et al. 2016, proportional): "
                                     "minibatches drawn by TD error, one-step targets only")
    # Static (not hyper-parameter leaves), so that a run without prioritized replay keeps the
    # training state, and the checkpoints, it had before these fields.
    priority_alpha: float = field(0.6, "prioritized replay: P(i) ~ priority^alpha (0 = uniform)",
                                  static=True)
    priority_beta: float = field(0.4, "prioritized replay: importance-sampling exponent at the "
                                      "start, annealed linearly to 1 over the run", static=True)
    exploration_steps: int = field(0, "env steps (per seed) of epsilon decay; 0 = use the fraction")
    lr: float = field(1e-3, "learning rate", low=0.0, low_open=True)
    anneal_lr: bool = field(False, "decay the learning rate linearly to 0 over the run's updates")
    gamma: float = field(0.99, "discount factor", low=0.0, low_open=True, high=1.0)
    reward_scale: float = field(1.0, "rewards are multiplied by this in the TD target (Q-values "
                                     "are then in scaled units; the greedy policy is not)",
                                low=0.0, low_open=True)
    n_step: int = field(1, "n-step TD targets: sum up to n rewards of one env, then bootstrap "
                           "(the buffer rounds up to a multiple of num_envs)")
    tau: float = field(1.0, "target update: 1 = hard copy every period, < 1 = Polyak every update",
                       low=0.0, high=1.0)
    eps_start: float = field(1.0, "initial epsilon", low=0.0, high=1.0)
    eps_end: float = field(0.05, "final epsilon", low=0.0, high=1.0)
    explore_mu: float = field(0.0, "temporally-extended epsilon-greedy (Dabney et al. 2021): an "
                                   "exploratory action is repeated for n steps, P(n >= k) = "
                                   "k^(1 - mu), capped at 10,000; 0 = one step (plain "
                                   "epsilon-greedy); the paper's mu is 2", static=True)
    exploration_fraction: float = field(0.2, "fraction of the run over which epsilon decays",
                                        low=0.0, high=1.0)
    max_grad_norm: float = field(10.0, "global gradient-norm clip", low=0.0, low_open=True)
    stacked_forward: bool = field(False, "MLP nets: all Q-values of a TD step in one vmapped "
                                         "forward pass (fewer kernels, yet slower on an H100: "
                                         "1.03e6 against 1.08e6 steps/s at rejax's config)")
    fused_forward: bool = field(False, "the target net's Q-values of all gradient steps of an "
                                       "update in one pass before them (exact: the target is "
                                       "fixed within an update): fewer, larger kernels")
    unroll_gradient_steps: bool = field(False, "the TD steps of an update as straight-line code, "
                                               "no inner loop: the same arithmetic up to float "
                                               "rounding (XLA fuses it differently), a longer "
                                               "compile")


@struct.dataclass
class Explore:
    """Per env, the exploratory action being repeated and how many more steps it runs."""

    action: jax.Array  # [N] int32
    steps_left: jax.Array  # [N] int32


@struct.dataclass
class Priorities:
    """Prioritized replay's state: a priority per buffer slot and the largest one yet (what a
    new transition enters at)."""

    p: jax.Array  # [capacity] float32 (0 for an empty slot)
    max: jax.Array  # float32, starts at 1


PRIORITY_EPS = 1e-6  # added to |TD error|: a transition replayed at error 0 can be drawn again


def masked_priority(priority, batch):
    """A priority as written, or 0 where the batch holds a batch env's reset step (mask 0, as
    Atari's): it weighs nothing in the loss, so drawn it would fill a batch slot for nothing,
    and its TD error, never trained down, would keep it drawn."""
    return priority * batch["mask"] if "mask" in batch else priority


@struct.dataclass
class DQNState:
    params: dict
    target_params: dict
    opt_state: object
    buffer: replay.ReplayState
    env: EnvCarry
    key: jax.Array
    hp: dict
    updates: jax.Array
    explore: Explore | None  # None with explore_mu = 0 (plain epsilon-greedy keeps no state)
    priorities: Priorities | None = None  # None without prioritized replay


MAX_EXPLORE_STEPS = 10_000  # the cap on one repeated exploratory action (Dabney et al.'s)


def epsilon(hp, env_steps, decay_steps):
    frac = jnp.clip(env_steps / jnp.maximum(decay_steps, 1.0), 0.0, 1.0)
    return hp["eps_start"] + frac * (hp["eps_end"] - hp["eps_start"])


def explore_duration(key, shape, mu):
    """Steps to repeat an exploratory action: n = floor(u^(-1 / (mu - 1))) for u ~ U(0, 1], so
    P(n >= k) = k^(1 - mu) (a discrete Pareto; mu = 2: half the actions last one step, 1 in 25
    lasts 25 or more), capped at MAX_EXPLORE_STEPS. Dabney et al. draw from a zeta distribution,
    P(n) ~ n^(-mu), whose tail is the same power; this one needs no table."""
    u = 1.0 - jax.random.uniform(key, shape)  # (0, 1]
    n = jnp.floor(jnp.minimum(u ** (-1.0 / (mu - 1.0)), MAX_EXPLORE_STEPS))
    return n.astype(jnp.int32)


def explore_actions(key, greedy_action, explore: Explore, eps, mu, num_actions):
    """Temporally-extended epsilon-greedy: an env in the middle of an exploratory action takes
    it again; any other env starts one with probability eps (a uniform action, held for
    `explore_duration` steps) or acts greedily. Returns (actions, Explore after this step)."""
    k_start, k_action, k_len = jax.random.split(key, 3)
    shape = greedy_action.shape
    busy = explore.steps_left > 0
    start = ~busy & (jax.random.uniform(k_start, shape) < eps)
    new_action = jax.random.randint(k_action, shape, 0, num_actions).astype(jnp.int32)
    held = jnp.where(start, new_action, explore.action)
    action = jnp.where(busy | start, held, greedy_action)
    steps_left = jnp.where(busy, explore.steps_left - 1,
                           jnp.where(start, explore_duration(k_len, shape, mu) - 1, 0))
    return action, Explore(held, steps_left)


def make_q_net(config: DQNConfig, num_actions: int, obs_shape):
    """The Q-network of a config: the Nature CNN for [C, H, W] frames, else the MLP."""
    if len(obs_shape) == 3:
        return NatureCNN(num_actions, config.dueling)
    return QNet(num_actions, tuple(config.hidden), config.activation, config.dueling,
                config.layer_norm)


def q_values(q_net, params, target_params, obs, next_obs, double: bool, stacked: bool,
             q_t=None):
    """(Q(obs), Q_target(next_obs), Q(next_obs) or None): every Q-value the TD loss needs.

    stacked: one forward pass over the parameter sets stacked on a new axis (vmap), so each
    layer is one batched matmul instead of two or three: fewer, larger kernels per TD step,
    which is what bounds a small learner on a GPU. Only Q(obs) carries a gradient.
    q_t: Q_target(next_obs), computed before the TD steps (`fused_forward`); the passes left
    (Q(obs), and Q(next_obs) for double targets) are made either way.
    """
    frozen = jax.lax.stop_gradient
    nets, inputs = [params], [obs]
    if q_t is None:
        nets, inputs = nets + [frozen(target_params)], inputs + [next_obs]
    if double:
        nets, inputs = nets + [frozen(params)], inputs + [next_obs]
    if not stacked:
        q = [q_net.apply(p, x) for p, x in zip(nets, inputs)]
    else:
        q = list(jax.vmap(q_net.apply)(jax.tree.map(lambda *p: jnp.stack(p), *nets),
                                       jnp.stack(inputs)))
    q_tm1, rest = q[0], q[1:]
    if q_t is None:
        q_t, rest = rest[0], rest[1:]
    return q_tm1, frozen(q_t), rest[0] if double else None


def dqn_loss(q_net, params, target_params, batch, double: bool, kind: str,
             stacked: bool = False, q_t=None, reward_scale=1.0):
    """The TD loss of a minibatch: obs, action, reward, discount (gamma * (1 - terminated), or
    its n-step form), next_obs, and optionally mask (see `agents.common.replay_batch`).
    reward_scale multiplies the (n-step) reward: with the Huber loss's unit threshold it sets
    how far a large reward (a lander's +-100 to +-200 at the end) pulls Q before the gradient
    saturates."""
    q_tm1, q_t, q_t_online = q_values(q_net, params, target_params, batch["obs"],
                                      batch["next_obs"], double, stacked, q_t)
    discount, reward = batch["discount"], batch["reward"] * reward_scale
    if double:
        target = losses.double_q_learning_target(reward, discount, q_t, q_t_online)
    else:
        target = losses.q_learning_target(reward, discount, q_t)
    err = losses.td_error(q_tm1, batch["action"], target)
    per_item = losses.huber(err) if kind == "huber" else 0.5 * err**2
    if "weight" in batch:  # prioritized replay's importance-sampling correction
        per_item = per_item * batch["weight"]
    # A batch env's reset steps (Atari) are stored with mask 0: they weigh nothing.
    loss = losses.masked_mean(per_item, batch.get("mask"))
    return loss, {"loss": loss, "q_mean": jnp.mean(q_tm1),
                  "td_abs": jax.lax.stop_gradient(jnp.abs(err))}


def make(env, env_params, config: DQNConfig = DQNConfig(), total_steps: int | None = None
         ) -> Algorithm:
    vec_env = vec_env_for(env, env_params, config.num_envs)
    if not vec_env.discrete:
        raise ValueError("dqn needs a discrete action space")
    if config.loss not in ("huber", "mse"):
        raise ValueError(f"unknown loss {config.loss!r}; choose huber or mse")
    if config.batch_size > config.buffer_size or config.num_envs > config.buffer_size:
        raise ValueError("buffer_size must be at least batch_size and num_envs")
    defaults = DQNConfig()
    if not config.prioritized and (config.priority_alpha, config.priority_beta) != (
            defaults.priority_alpha, defaults.priority_beta):
        raise ValueError("priority_alpha and priority_beta apply to prioritized replay: "
                         "add --prioritized")
    if config.prioritized and config.n_step != 1:
        raise ValueError("prioritized replay takes one-step targets (n_step 1), "
                         f"got n_step {config.n_step}")
    if config.explore_mu != 0 and not config.explore_mu > 1:
        raise ValueError(f"explore_mu must be 0 (off) or above 1, got {config.explore_mu}")
    image = len(vec_env.obs_shape) == 3  # [C, H, W] frames: the Nature CNN
    if image and config.layer_norm:
        raise ValueError("layer_norm applies to the MLP Q-network, not the Nature CNN of "
                         "image observations")
    q_net = make_q_net(config, vec_env.action_dim, vec_env.obs_shape)
    masked = vec_env.masks_steps
    plan = replay_plan(config)
    budget = float(total_steps or 100_000)
    num_updates = num_updates_for(total_steps, config.num_envs)

    tx = optimizer_fn(config, "adam")

    def target_q_values(target_params, next_obs):
        """[G, B, A] target Q-values of G minibatches in one pass (`fused_forward`), or None."""
        if not config.fused_forward:
            return None
        flat = next_obs.reshape((-1,) + next_obs.shape[2:])
        return q_net.apply(target_params, flat).reshape(next_obs.shape[:2] + (-1,))

    def act(params, obs, key, greedy=False, eps=None):
        q = q_net.apply(params, obs)
        greedy_action = jnp.argmax(q, axis=-1).astype(jnp.int32)
        if greedy:
            return greedy_action
        k1, k2 = jax.random.split(key)
        eps = config.eps_end if eps is None else eps
        random_action = jax.random.randint(k1, greedy_action.shape, 0, vec_env.action_dim)
        return jnp.where(jax.random.uniform(k2, greedy_action.shape) < eps, random_action,
                         greedy_action)

    def init(key, hp=None):
        hp = hyperparams(config) if hp is None else hp
        k_net, k_env, key = jax.random.split(key, 3)
        obs, env_state = vec_env.reset(k_env)
        params = q_net.init(k_net, obs[0])
        example = replay.transition_item(obs[0], jnp.int32(0), masked,
                                         done=plan.store_done)
        no_option = jnp.zeros(obs.shape[0], jnp.int32)
        explore = Explore(no_option, no_option) if config.explore_mu else None
        priorities = (Priorities(jnp.zeros(plan.capacity, jnp.float32), jnp.float32(1.0))
                      if config.prioritized else None)
        return DQNState(params, params, tx(hp).init(params),
                        replay.init(example, plan.capacity), EnvCarry(env_state, obs), key,
                        hp, jnp.int32(0), explore, priorities)

    def learn(carry, xs):
        params, opt_state, target_params, hp = carry
        batch, q_t = xs
        grads, metrics = jax.grad(dqn_loss, argnums=1, has_aux=True)(
            q_net, params, target_params, batch, config.double, config.loss,
            stacked=config.stacked_forward and not image, q_t=q_t,
            reward_scale=hp.get("reward_scale", 1.0)
        )
        params, opt_state = apply_gradients(tx(hp), grads, opt_state, params, hp["lr"])
        return (params, opt_state, target_params, hp), metrics

    def update(state: DQNState):
        key, k_roll, k_learn = jax.random.split(state.key, 3)
        decay_steps = config.exploration_steps or state.hp["exploration_fraction"] * budget
        eps = epsilon(state.hp, state.updates * config.num_envs, decay_steps)
        explore = state.explore
        if config.explore_mu:
            k_roll, k_explore = jax.random.split(k_roll)
            greedy_action = act(state.params, state.env.obs, None, greedy=True)
            action, explore = explore_actions(k_explore, greedy_action, explore, eps,
                                              config.explore_mu, vec_env.action_dim)
            policy = lambda k, obs: (action, jnp.zeros(obs.shape[0]))  # noqa: E731
        else:
            policy = lambda k, obs: (  # noqa: E731
                act(state.params, obs, k, greedy=False, eps=eps), jnp.zeros(obs.shape[0]))
        env_carry, traj = rollout(vec_env, policy, state.env, k_roll, 1)
        if explore is not None:  # an exploratory action ends with its episode
            explore = explore.replace(
                steps_left=jnp.where(traj.episode_done[0], 0, explore.steps_left))
        items = replay.transitions(traj, masked, done=plan.store_done)
        prios = state.priorities
        if prios is not None:  # new transitions enter at the largest priority yet
            prios = prios.replace(p=prios.p.at[replay.added_slots(
                state.buffer, config.num_envs)].set(masked_priority(prios.max, items)))
        state = state.replace(buffer=replay.add(state.buffer, items), env=env_carry, key=key,
                              explore=explore)
        # Prioritized replay's importance-sampling exponent, annealed to 1 over the run.
        beta = (None if prios is None else config.priority_beta
                + (1.0 - config.priority_beta)
                * jnp.minimum(state.updates / float(num_updates or budget / config.num_envs),
                              1.0))

        def draw(buffer, p, k):
            if prios is None:
                return replay_batch(buffer, k, config.batch_size, config.n_step,
                                    config.num_envs, state.hp["gamma"])
            return prioritized_batch(buffer, p.p, k, config.batch_size, state.hp["gamma"],
                                     config.priority_alpha, beta)

        # The minibatches are drawn first; only the learner's leaves go through the cond and
        # the scan.
        def train(operands):
            params, opt_state, buffer, p = operands
            keys = jax.random.split(k_learn, config.gradient_steps)
            batches = jax.vmap(lambda k: draw(buffer, p, k))(keys)
            q_t = target_q_values(state.target_params, batches["next_obs"])
            hp = {**state.hp, "lr": lr}
            (params, opt_state, _, _), metrics = jax.lax.scan(
                learn, (params, opt_state, state.target_params, hp), (batches, q_t),
                unroll=config.unroll_gradient_steps)
            td_abs = metrics.pop("td_abs")  # [G, B]
            if p is not None:  # the replayed transitions' new priorities
                new = masked_priority(td_abs + PRIORITY_EPS, batches)
                p = Priorities(p.p.at[batches["idx"].reshape(-1)].set(new.reshape(-1)),
                               jnp.maximum(p.max, jnp.max(new)))
            return (params, opt_state, p), jax.tree.map(jnp.mean, metrics)

        def skip(operands):
            params, opt_state, _, p = operands
            return (params, opt_state, p), {"loss": jnp.float32(0.0),
                                            "q_mean": jnp.float32(0.0)}

        lr = learning_rate(state.hp["lr"], state.updates, num_updates, config.anneal_lr)
        ready = state.buffer.size >= plan.learning_starts
        (params, opt_state, prios), metrics = jax.lax.cond(
            ready, train, skip, (state.params, state.opt_state, state.buffer, prios))
        state = state.replace(params=params, opt_state=opt_state, priorities=prios)
        if beta is not None:
            metrics = {**metrics, "priority_beta": beta}
        updates = state.updates + 1
        # tau < 1: Polyak every update; tau = 1: a hard copy every target_update_period updates.
        copy_now = (state.hp["tau"] < 1.0) | (updates % config.target_update_period == 0)
        tau = jnp.where(copy_now, state.hp["tau"], 0.0)
        target = losses.polyak(state.target_params, state.params, tau)
        metrics = {**metrics, "epsilon": eps, "lr": jnp.asarray(lr, jnp.float32),
                   **episode_metrics(traj)}
        return state.replace(target_params=target, updates=updates), metrics

    return make_algorithm("dqn", config, vec_env, init=init, update=update, act=act,
                          policy_params=lambda state: state.params,
                          steps_per_update=config.num_envs)
