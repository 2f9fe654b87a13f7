"""Small pure loss and target functions, rlax-style: time-major [T, ...] where a rollout is involved.

Naming: `_tm1` is the transition's source step, `_t` its destination. `discount_t` already holds
gamma * (1 - terminated_t): it is zero where the episode terminated (no bootstrap) and gamma where
it was truncated or goes on (bootstrap from the next / final observation).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def discounted_returns(reward_t, discount_t, bootstrap):
    """G_t = r_t + discount_t * G_{t+1}, with G_T = bootstrap. Shapes [T, ...] -> [T, ...]."""

    def body(g_next, xs):
        r, d = xs
        g = r + d * g_next
        return g, g

    _, returns = jax.lax.scan(body, bootstrap, (reward_t, discount_t), reverse=True)
    return returns


def gae_advantages(reward_t, value_tm1, value_t, discount_t, continue_t, lam):
    """Generalised advantage estimation (Schulman et al. 2016), time-major.

    delta_t = r_t + discount_t * V(s_{t+1}) - V(s_t)
    A_t     = delta_t + lam * discount_t * continue_t * A_{t+1}

    `value_t` is the value of the next observation (the final one when the episode ended);
    `continue_t` is 0 where the episode ended in any way, so advantages never cross episodes.
    Returns (advantages, value targets = advantages + value_tm1).
    """
    delta = reward_t + discount_t * value_t - value_tm1

    def body(a_next, xs):
        d, disc, cont = xs
        a = d + lam * disc * cont * a_next
        return a, a

    _, adv = jax.lax.scan(
        body, jnp.zeros_like(delta[0]), (delta, discount_t, continue_t), reverse=True
    )
    return adv, adv + value_tm1


def n_step_return(reward, terminated, done, gamma):
    """n-step TD targets' parts from n consecutive transitions of one env, time-major [n, ...].

    The sum runs until the first transition whose episode ended (`done`: terminated or
    truncated) or the n-th, index k:
        return   = sum_{j <= k} gamma^j r_j
        discount = gamma^(k+1) * (1 - terminated_k)
    so the target is `return + discount * Q(next_obs_k)`: a truncated episode bootstraps from
    its final observation, a terminated one does not. Returns (return, discount, k).
    """
    n = reward.shape[0]
    powers = gamma ** jnp.arange(n, dtype=reward.dtype).reshape((n,) + (1,) * (reward.ndim - 1))
    done = done.astype(reward.dtype)
    # alive_j = 1 while no earlier transition of the window ended the episode
    alive = jnp.cumprod(jnp.concatenate([jnp.ones_like(done[:1]), 1.0 - done[:-1]]), axis=0)
    ret = jnp.sum(powers * alive * reward, axis=0)
    last = jnp.sum(alive, axis=0).astype(jnp.int32) - 1
    term = jnp.take_along_axis(terminated.astype(reward.dtype), last[None], axis=0)[0]
    discount = gamma ** (last + 1).astype(reward.dtype) * (1.0 - term)
    return ret, discount, last


def masked_mean(x, mask=None):
    if mask is None:
        return jnp.mean(x)
    mask = mask.astype(x.dtype)
    return jnp.sum(x * mask) / jnp.maximum(jnp.sum(mask), 1.0)


def normalize(x, mask=None, eps=1e-8):
    """(x - mean) / std over the (masked) entries."""
    mean = masked_mean(x, mask)
    var = masked_mean((x - mean) ** 2, mask)
    return (x - mean) / (jnp.sqrt(var) + eps)


def policy_gradient_loss(log_prob, advantage, mask=None):
    """-E[log pi(a|s) * A] (Williams 1992); advantages carry no gradient."""
    return -masked_mean(log_prob * jax.lax.stop_gradient(advantage), mask)


def entropy_loss(entropy, mask=None):
    """-E[H(pi(.|s))]: minimising it raises the entropy."""
    return -masked_mean(entropy, mask)


def value_loss(value, target, mask=None):
    """0.5 * E[(V(s) - target)^2]; the target carries no gradient."""
    return 0.5 * masked_mean((value - jax.lax.stop_gradient(target)) ** 2, mask)


def ppo_clip_loss(ratio, advantage, clip_eps, mask=None):
    """-E[min(r A, clip(r, 1-eps, 1+eps) A)] (Schulman et al. 2017)."""
    advantage = jax.lax.stop_gradient(advantage)
    clipped = jnp.clip(ratio, 1.0 - clip_eps, 1.0 + clip_eps)
    return -masked_mean(jnp.minimum(ratio * advantage, clipped * advantage), mask)


def huber(x, delta=1.0):
    """Huber loss: 0.5 x^2 for |x| <= delta, else delta (|x| - 0.5 delta)."""
    abs_x = jnp.abs(x)
    quadratic = jnp.minimum(abs_x, delta)
    return 0.5 * quadratic**2 + delta * (abs_x - quadratic)


def q_learning_target(r_t, discount_t, q_t):
    """r_t + discount_t * max_a Q_target(s_t, a) (Mnih et al. 2015). q_t: [..., A]."""
    return r_t + discount_t * jnp.max(q_t, axis=-1)


def double_q_learning_target(r_t, discount_t, q_t_target, q_t_online):
    """r_t + discount_t * Q_target(s_t, argmax_a Q_online(s_t, a)) (van Hasselt et al. 2016)."""
    a_star = jnp.argmax(q_t_online, axis=-1)
    return r_t + discount_t * jnp.take_along_axis(q_t_target, a_star[..., None], -1)[..., 0]


def td_error(q_tm1, a_tm1, target):
    """target - Q(s_tm1, a_tm1); the target carries no gradient. q_tm1: [..., A]."""
    q_a = jnp.take_along_axis(q_tm1, a_tm1[..., None].astype(jnp.int32), -1)[..., 0]
    return jax.lax.stop_gradient(target) - q_a


def polyak(target, online, tau):
    """target <- (1 - tau) * target + tau * online, leaf by leaf."""
    return jax.tree.map(lambda t, o: (1.0 - tau) * t + tau * o, target, online)


def clipped_double_q_target(reward, discount, next_q, bonus=0.0):
    """reward + discount * (min_i Q'_i + bonus); next_q: [n_critics, B] (n = 1: DDPG; 2: TD3's
    clipped double Q). SAC's soft target has bonus = -alpha log pi(a'|s')."""
    return reward + discount * (jnp.min(next_q, axis=0) + bonus)


def categorical_projection(probs, support, reward, discount, bonus=0.0):
    """The C51 target (Bellemare et al. 2017): the distribution `probs` [B, K] over the evenly
    spaced atoms `support` [K], moved to reward + discount * (z + bonus) and projected back onto
    the atoms (clipped to [z_0, z_K-1]; each moved atom's mass split between its two neighbours
    in proportion to their nearness). reward, discount: [B]; bonus: scalar or [B]."""
    k = support.shape[0]
    v_min, v_max = support[0], support[-1]
    dz = (v_max - v_min) / (k - 1)
    bonus = jnp.broadcast_to(jnp.asarray(bonus, probs.dtype), reward.shape)
    tz = reward[:, None] + discount[:, None] * (support[None, :] + bonus[:, None])
    b = (jnp.clip(tz, v_min, v_max) - v_min) / dz  # [B, K] fractional atom index
    lower = jnp.clip(jnp.floor(b), 0, k - 1)
    upper = jnp.clip(lower + 1, 0, k - 1)
    w_upper = b - lower  # 0 where b sits on an atom: all its mass to `lower`
    rows = jnp.arange(probs.shape[0])[:, None]
    out = jnp.zeros_like(probs)
    out = out.at[rows, lower.astype(jnp.int32)].add(probs * (1.0 - w_upper))
    return out.at[rows, upper.astype(jnp.int32)].add(probs * w_upper)


def categorical_td_loss(logits, target_probs):
    """E[-sum_k target_k log softmax(logits)_k]: the cross-entropy of a categorical critic's
    prediction [.., B, K] against its projected target [B, K] (no gradient into the target)."""
    log_p = jax.nn.log_softmax(logits, axis=-1)
    return -jnp.mean(jnp.sum(jax.lax.stop_gradient(target_probs) * log_p, axis=-1))
