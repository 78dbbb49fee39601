"""Cartpole with gymnasium ``CartPole-v1`` dynamics, as a pure JAX environment.

Matches ``gymnasium.envs.classic_control.CartPoleEnv`` (docs/decisions.md,
"Cartpole termination angle"): Euler integration with tau = 0.02, force 10, gravity 9.8, cart
mass 1, pole mass 0.1, pole half-length 0.5. The episode
terminates when |x| > 2.4 or |theta| > 12 degrees and is truncated after 500 steps. The reward is
1 for every step, the failing step included. Reset draws the 4-vector from U(-0.05, 0.05).

Gymnasium computes in float64; this env computes in float32 (observations are float32 in both),
so trajectories agree to about 1e-6 per step (``tests/test_envs_cartpole.py`` checks 1e-4).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from offzero.envs.core import State, check_action, check_state, finish_step

GRAVITY = 9.8
MASSCART = 1.0
MASSPOLE = 0.1
TOTAL_MASS = MASSCART + MASSPOLE
LENGTH = 0.5  # half the pole's length
POLEMASS_LENGTH = MASSPOLE * LENGTH
FORCE_MAG = 10.0
TAU = 0.02
THETA_THRESHOLD = 12 * 2 * math.pi / 360
X_THRESHOLD = 2.4


class Cartpole:
    """Cartpole-v1. Actions: 0 = push left, 1 = push right; both always legal.

    The physics state ``[4]`` float32 ``(x, x_dot, theta, theta_dot)`` *is* the observation;
    ``State.inner`` is the empty tuple (a duplicate would cost an extra kernel per vmapped step).
    """

    name = "cartpole"
    num_actions = 2
    observation_shape = (4,)
    num_players = 1
    max_episode_steps = 500
    stochastic_reset = True

    def reset(self, key: jax.Array) -> State:
        """A fresh episode with the physics state drawn from U(-0.05, 0.05)^4."""
        return self.state_from(jax.random.uniform(key, (4,), jnp.float32, -0.05, 0.05))

    def state_from(self, x: jax.Array, step_count: int | jax.Array = 0) -> State:
        """A non-terminal state with physics state ``x`` ``[4]`` (e.g. copied from gymnasium)."""
        x = jnp.asarray(x, jnp.float32)
        if x.shape != (4,):
            raise ValueError(f"cartpole: state_from expects a [4] vector, got shape {x.shape}")
        return State(
            observation=x,
            reward=jnp.zeros((), jnp.float32),
            terminated=jnp.zeros((), jnp.bool_),
            truncated=jnp.zeros((), jnp.bool_),
            legal_action_mask=jnp.ones((2,), jnp.bool_),
            current_player=jnp.zeros((), jnp.int32),
            step_count=jnp.asarray(step_count, jnp.int32),
            illegal_action=jnp.zeros((), jnp.bool_),
            inner=(),
        )

    def step(self, state: State, action: jax.Array) -> State:
        """One Euler step of tau seconds under ``action`` (int32 scalar)."""
        action = check_action(self, action)
        check_state(self, state)
        x, x_dot, theta, theta_dot = (state.observation[i] for i in range(4))
        force = jnp.where(action == 1, FORCE_MAG, -FORCE_MAG).astype(jnp.float32)
        costheta = jnp.cos(theta)
        sintheta = jnp.sin(theta)
        temp = (force + POLEMASS_LENGTH * theta_dot**2 * sintheta) / TOTAL_MASS
        thetaacc = (GRAVITY * sintheta - costheta * temp) / (
            LENGTH * (4.0 / 3.0 - MASSPOLE * costheta**2 / TOTAL_MASS)
        )
        xacc = temp - POLEMASS_LENGTH * thetaacc * costheta / TOTAL_MASS
        phys = jnp.stack([
            x + TAU * x_dot,
            x_dot + TAU * xacc,
            theta + TAU * theta_dot,
            theta_dot + TAU * thetaacc,
        ])
        terminated = (jnp.abs(phys[0]) > X_THRESHOLD) | (jnp.abs(phys[2]) > THETA_THRESHOLD)
        new = state.replace(
            observation=phys,
            reward=jnp.ones((), jnp.float32),
            terminated=terminated,
        )
        return finish_step(self, state, action, new)
