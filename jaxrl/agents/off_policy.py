"""What the replay agents with a continuous actor share (DDPG, TD3, SAC): one env step of every
env into the buffer, then `gradient_steps` learning steps once the buffer holds
`learning_starts` transitions."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from jaxrl import losses, replay
from jaxrl.agents.common import obs_norm_fold
from jaxrl.algorithm import field
from jaxrl.networks import QCritic
from jaxrl.rollout import rollout


@dataclasses.dataclass(frozen=True)
class OffPolicyConfig:
    """The fields DDPG, TD3 and SAC share: the replay, the networks, the critics' targets."""

    num_envs: int = field(4, "parallel environments (each update steps every one once)")
    buffer_size: int = field(100_000, "replay capacity (transitions, kept on the device)")
    batch_size: int = field(256, "minibatch size")
    learning_starts: int = field(2_000, "random-action transitions before learning starts")
    gradient_steps: int = field(1, "learning steps (critics, actor) per update")
    hidden: tuple[int, ...] = field((256, 256), "hidden layer widths of actor and critics")
    critic_hidden: tuple[int, ...] = field((), "hidden layer widths of the critics, when wider "
                                                "than the actor's (empty: hidden)", empty_ok=True)
    activation: str = field("relu", "activation: tanh, relu, elu, gelu or silu")
    layer_norm: bool = field(False, "LayerNorm before each hidden activation of the critics")
    actor_lr: float = field(1e-3, "actor learning rate", low=0.0, low_open=True)
    critic_lr: float = field(1e-3, "critic learning rate", low=0.0, low_open=True)
    gamma: float = field(0.99, "discount factor", low=0.0, low_open=True, high=1.0)
    n_step: int = field(1, "n-step TD targets: sum up to n rewards of one env, then bootstrap "
                           "(the buffer rounds up to a multiple of num_envs)")
    tau: float = field(0.005, "Polyak coefficient of the target networks", low=0.0, high=1.0)
    num_atoms: int = field(1, "1: scalar critics; more: categorical (C51) critics over this "
                              "many atoms evenly spaced in [v_min, v_max]")
    v_min: float = field(-100.0, "lowest atom of a categorical critic (num_atoms > 1)",
                         static=True)
    v_max: float = field(100.0, "highest atom of a categorical critic (num_atoms > 1)",
                         static=True)
    max_grad_norm: float = field(10.0, "gradient-norm clip of each network", low=0.0,
                                 low_open=True)
    normalize_obs: bool = field(False, "standardise observations by running statistics (kept "
                                "in the state; the replay keeps raw observations)")
    unroll_gradient_steps: bool = field(False, "the gradient steps of an update as straight-line "
                                               "code, no inner loop: the same arithmetic up to "
                                               "float rounding, a longer compile")


def check_config(config: OffPolicyConfig):
    if config.batch_size > config.buffer_size or config.num_envs > config.buffer_size:
        raise ValueError("buffer_size must be at least batch_size and num_envs")
    if config.num_atoms > 1 and not config.v_min < config.v_max:
        raise ValueError(f"v_min must be below v_max, got {config.v_min} and {config.v_max}")


class Critics:
    """One Q critic, or twin critics as one stacked parameter pytree [2, ...]; scalar, or
    categorical over `num_atoms` atoms (C51). `all` gives every critic's expected Q [n, B];
    `target` the TD target from the target critics' outputs (clipped double Q: the critic with
    the smaller value, per sample); `loss` the critics' summed regression (squared error, or
    cross-entropy against the projected target distribution)."""

    def __init__(self, critic, twin: bool, support=None):
        """critic: a module with init / apply(params, obs, action) (a `QCritic`); support:
        the atoms [K] of a categorical critic, None for a scalar one."""
        self.critic, self.n, self.support = critic, 2 if twin else 1, support

    def init(self, key, obs, action):
        if self.n == 1:
            return self.critic.init(key, obs, action)
        return jax.vmap(self.critic.init, in_axes=(0, None, None))(
            jax.random.split(key, self.n), obs, action)

    def apply(self, params, obs, action):  # [n, B] values, or [n, B, K] logits
        if self.n == 1:
            return self.critic.apply(params, obs, action)[None]
        return jax.vmap(self.critic.apply, in_axes=(0, None, None))(params, obs, action)

    def value(self, out):  # [n, B]: the expected Q of apply's output
        if self.support is None:
            return out
        return jnp.sum(jax.nn.softmax(out, axis=-1) * self.support, axis=-1)

    def all(self, params, obs, action):  # [n, B]
        return self.value(self.apply(params, obs, action))

    def first(self, params, obs, action):  # [B]: the critic DDPG's actor climbs
        if self.n > 1:  # the first critic's parameters alone: the other's forward is not needed
            params = jax.tree.map(lambda x: x[0], params)
        return self.value(self.critic.apply(params, obs, action))

    def target(self, next_out, reward, discount, bonus=0.0):
        """The TD target of the target critics' output at (s', a'): a value [B], or the
        distribution [B, K] of the critic whose projected target has the smaller mean."""
        if self.support is None:
            return losses.clipped_double_q_target(reward, discount, next_out, bonus)
        project = lambda p: losses.categorical_projection(  # noqa: E731
            p, self.support, reward, discount, bonus)
        dists = jax.vmap(project)(jax.nn.softmax(next_out, axis=-1))  # [n, B, K]
        lowest = jnp.argmin(jnp.sum(dists * self.support, axis=-1), axis=0)  # [B]
        return jnp.take_along_axis(dists, lowest[None, :, None], axis=0)[0]

    def loss(self, params, batch, target):
        """The sum over critics of 0.5 E[(Q(s, a) - target)^2], or of the cross-entropy."""
        out = self.apply(params, batch["obs"], batch["action"])
        if self.support is None:
            loss = self.n * losses.value_loss(out, jnp.broadcast_to(target, out.shape))
            q = out
        else:
            loss = self.n * losses.categorical_td_loss(out, target)
            q = self.value(out)
        return loss, {"critic_loss": loss, "q_mean": jnp.mean(q[0])}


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
                unroll: bool = False, group: int = 1):
    """`gradient_steps` calls of `learn(state, (key, step)) -> (state, metrics)` in a scan
    (step: the global learning step, for delayed updates), their metrics averaged; none, and
    zero metrics, while the buffer holds fewer than `learning_starts` transitions.

    With `group` g > 1 (dividing `gradient_steps`), `learn` takes g steps at once: its keys [g]
    and steps [g], the first of which is a multiple of g (TD3's delayed actor moves at that
    one, so each group's pattern is fixed in the program rather than masked at run time)."""
    if gradient_steps % group:
        raise ValueError(f"group {group} must divide gradient_steps {gradient_steps}")
    keys = jax.random.split(key, gradient_steps)

    def grouped(x):
        return x if group == 1 else x.reshape(gradient_steps // group, group, *x.shape[1:])

    def train(state):
        steps = state.updates * gradient_steps + jnp.arange(gradient_steps)
        state, m = jax.lax.scan(learn, state, (grouped(keys), grouped(steps)), unroll=unroll)
        return state, jax.tree.map(jnp.mean, m)

    def skip(state):
        first = (grouped(keys)[0], grouped(state.updates + jnp.arange(gradient_steps))[0])
        shapes = jax.eval_shape(lambda s: learn(s, first)[1], state)
        return state, jax.tree.map(lambda s: jnp.zeros((), s.dtype), shapes)  # as the means

    return jax.lax.cond(state.buffer.size >= learning_starts, train, skip, state)


def critics_for(config: OffPolicyConfig, twin: bool) -> Critics:
    """The critics a config asks for: its widths, LayerNorm and atoms."""
    hidden = tuple(config.critic_hidden or config.hidden)
    support = (jnp.linspace(config.v_min, config.v_max, config.num_atoms)
               if config.num_atoms > 1 else None)
    return Critics(QCritic(hidden, config.activation, config.layer_norm, config.num_atoms), twin,
                   support)
