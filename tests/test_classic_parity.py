"""Parity of the five classic-control envs with gymnasium's own implementations.

The JAX env (float32) runs a long random-action trajectory with auto-reset; gymnasium (float64)
replays it: at every reset its state is set from the JAX state, then both take the same actions.
"""

import functools
import json
import os
import subprocess
import sys

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs

NUM_STEPS = 10_000

# JAX state -> gymnasium's `unwrapped.state`.
TO_GYM_STATE = {
    "CartPole-v1": lambda s: np.array([s.x, s.x_dot, s.theta, s.theta_dot], np.float64),
    "Acrobot-v1": lambda s: np.array([s.theta1, s.theta2, s.dtheta1, s.dtheta2], np.float64),
    "MountainCar-v0": lambda s: np.array([s.position, s.velocity], np.float64),
    # gymnasium keeps this one's state in float32 itself.
    "MountainCarContinuous-v0": lambda s: np.array([s.position, s.velocity], np.float32),
    "Pendulum-v1": lambda s: np.array([s.theta, s.theta_dot], np.float64),
}


def random_actions(env, params, n, seed):
    space = env.action_space(params)
    rng = np.random.default_rng(seed)
    if isinstance(space, envs.Discrete):
        return rng.integers(0, space.n, size=n).astype(np.int32)
    # Beyond the bounds too, so that clipping and the unclipped action cost are exercised.
    return rng.uniform(1.5 * space.low, 1.5 * space.high, size=(n, *space.shape)).astype(np.float32)


@functools.partial(jax.jit, static_argnums=(0,))
def _rollout(env, params, key, actions):
    obs0, state0 = env.reset(key, params)

    def body(carry, xs):
        state, key = carry
        action = xs
        key, sub = jax.random.split(key)
        obs, next_state, reward, term, trunc, info = env.step(sub, state, action, params)
        out = dict(
            prev_state=state,
            obs=obs,
            next_state=next_state,
            final_obs=info["final_obs"],
            reward=reward,
            terminated=term,
            truncated=trunc,
        )
        return (next_state, key), out

    _, traj = jax.lax.scan(body, (state0, key), actions)
    return obs0, state0, traj


def _index(tree, i):
    return jax.tree.map(lambda x: np.asarray(x[i]), tree)


def jax_trajectory(env_id, seed=0):
    env, params = envs.make(env_id)
    actions = random_actions(env, params, NUM_STEPS, seed)
    obs0, state0, traj = _rollout(env, params, jax.random.key(seed), jnp.asarray(actions))
    return env, params, actions, np.asarray(obs0), state0, jax.tree.map(np.asarray, traj)


def gym_action(env_id, a):
    return a if a.ndim else int(a)


def whole_episode_comparison(env_id, seed=0):
    """Replay a JAX trajectory in gymnasium, resyncing the state only at resets.

    Returns (episodes, max |obs diff|, max |reward diff|, flag mismatches, per-episode number
    of leading steps within 1e-4).
    """
    env, params, actions, obs0, state0, traj = jax_trajectory(env_id, seed)
    ref = gym.make(env_id)
    to_gym = TO_GYM_STATE[env_id]

    def gym_reset(jax_state):
        ref.reset(seed=0)
        ref.unwrapped.state = to_gym(jax_state)
        if hasattr(ref.unwrapped, "steps_beyond_terminated"):
            ref.unwrapped.steps_beyond_terminated = None

    gym_reset(state0)
    max_obs_err = max_rew_err = 0.0
    episodes = flag_mismatches = 0
    agree, current, diverged = [], 0, False
    for t in range(NUM_STEPS):
        # gymnasium's TimeLimit counts the same steps as ours: both restart at every reset.
        obs, rew, term, trunc, _ = ref.step(gym_action(env_id, actions[t]))
        err = float(np.max(np.abs(obs - traj["final_obs"][t])))
        max_obs_err = max(max_obs_err, err)
        max_rew_err = max(max_rew_err, abs(float(rew) - float(traj["reward"][t])))
        flag_mismatches += int(bool(term) != bool(traj["terminated"][t]))
        flag_mismatches += int(bool(trunc) != bool(traj["truncated"][t]))
        diverged = diverged or err > 1e-4
        current += 0 if diverged else 1
        if traj["terminated"][t] or traj["truncated"][t]:
            episodes += 1
            agree.append(current)
            current, diverged = 0, False
            gym_reset(_index(traj["next_state"], t))
    return episodes, max_obs_err, max_rew_err, flag_mismatches, agree


@pytest.mark.parametrize("env_id", ["CartPole-v1", "MountainCar-v0", "MountainCarContinuous-v0"])
def test_whole_episodes_match_gymnasium(env_id):
    episodes, obs_err, rew_err, mismatches, _ = whole_episode_comparison(env_id)
    print(f"{env_id}: {episodes} episodes, max|dobs|={obs_err:.2e}, max|drew|={rew_err:.2e}")
    assert episodes >= 10
    assert mismatches == 0
    assert obs_err <= 1e-4
    assert rew_err <= 1e-4


@pytest.mark.parametrize("env_id", ["Acrobot-v1", "Pendulum-v1"])
def test_unstable_envs_stay_close_for_a_while(env_id):
    """Acrobot (chaotic) and Pendulum (unstable at the top) amplify float32 rounding.

    float32 against float64 therefore separates within an episode; measure for how long the two
    agree to 1e-4. The float64 run below shows the dynamics themselves are identical.
    """
    episodes, _, _, _, agree = whole_episode_comparison(env_id, seed=2)
    agree = np.array(agree)
    print(f"{env_id}: {episodes} episodes agree within 1e-4 for median {np.median(agree)} "
          f"steps, min {agree.min()}")
    assert episodes >= 10
    assert np.median(agree) >= 100


@pytest.mark.parametrize("env_id", ["Acrobot-v1", "Pendulum-v1"])
def test_unstable_envs_match_whole_episodes_in_float64(env_id):
    """With jax_enable_x64 (a subprocess, so the flag does not leak) whole episodes match."""
    code = (
        "import jax; jax.config.update('jax_enable_x64', True);"
        "import sys, json; sys.path.insert(0, 'tests');"
        "from test_classic_parity import whole_episode_comparison as w;"
        f"print(json.dumps(w({env_id!r}, seed=2)[:4]))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True,
        cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
    )
    episodes, obs_err, rew_err, mismatches = json.loads(out.stdout.strip().splitlines()[-1])
    print(f"{env_id} float64: {episodes} episodes, max|dobs|={obs_err:.2e}, max|drew|={rew_err:.2e}")
    assert episodes >= 10
    assert mismatches == 0
    assert obs_err <= 1e-4
    assert rew_err <= 1e-4


@pytest.mark.parametrize("env_id", list(TO_GYM_STATE))
def test_single_steps_match_gymnasium(env_id):
    """From the same state, one step at a time (the test that makes sense for chaotic Acrobot)."""
    env, params, actions, obs0, state0, traj = jax_trajectory(env_id, seed=1)
    ref = gym.make(env_id)
    ref.reset(seed=0)
    to_gym = TO_GYM_STATE[env_id]
    max_err = 0.0
    for t in range(NUM_STEPS):
        ref.unwrapped.state = to_gym(_index(traj["prev_state"], t))
        if hasattr(ref.unwrapped, "steps_beyond_terminated"):
            ref.unwrapped.steps_beyond_terminated = None
        obs, rew, term, _, _ = ref.unwrapped.step(gym_action(env_id, actions[t]))
        max_err = max(max_err, float(np.max(np.abs(obs - traj["final_obs"][t]))))
        assert abs(float(rew) - float(traj["reward"][t])) <= 1e-4
        assert bool(term) == bool(traj["terminated"][t]), f"terminated differs at step {t}"
    print(f"{env_id}: one-step max|dobs|={max_err:.2e}")
    assert max_err <= 1e-5
