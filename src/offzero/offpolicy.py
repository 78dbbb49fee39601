"""Off-policy targets from a greedy path replayed on a cloned environment (Algorithm 2).

At real step t the search tree gives a greedy path a^1..a^N (``offzero.greedy_path``). The
environment *before* the real action a_t is a pure value, so cloning it is free: we replay the
greedy actions on that copy with ``lax.scan`` and get real rewards u^1..u^N (to the mover). Then,
for k = 0..K,

    z^k = sum_{i < n_k} d^i u^{k+1+i} + d^{n_k} v(s^{k+n_k}),   n_k = min(td_steps, N' - k),

with d = discount (or -discount for two players, values from the mover's view), v the tree's node
values (or the network's), and N' = N cut at the step where the clone's episode ended. Past that
end the targets are absorbing: reward 0, value 0, uniform policy, no bootstrap, random action.
An illegal greedy move (TicTacToe interior nodes cover all 9 cells) ends the clone's episode by
the env contract (terminal no-op, reward 0), so it is absorbing too.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from offzero.greedy_path import GreedyPath, greedy_value_targets, visit_distribution


class OffPolicyTargets(NamedTuple):
    """Simulated-trajectory targets for one position (leading axes appear when vmapped).

    actions: ``[K+1]`` int32 (stored narrower, ``replay.index_dtype``), a^k fed to dynamics step k
             (entry 0 unused).
    reward: ``[K+1]`` u^k for k >= 1 (entry 0 unused, 0).
    value: ``[K+1]`` z^k.
    visits: ``[K+1, A]`` int32 (stored as ``replay.count_dtype``, one byte up to 255
            simulations), the visit counts of s^k's children; 0 at the leaf and past the end.
    mask: ``[K+1]`` bool, s^k is a real (non-absorbing) node of the path.
    policy (a property): ``[K+1, A]`` the policy target pi^k, :func:`visit_distribution` of
            ``visits``: the visit distribution at s^k, uniform at the leaf and past the end.

    This one type is what self-play computes, what the replay buffer stores per position (its
    ``extras``, leaves ``[G, T, ...]``) and what the learner samples and unrolls. Counts rather
    than distributions are stored: in one byte they take a quarter of the memory of float32,
    and they read back as the same distributions (up to the last bit of the division).
    """

    actions: jax.Array
    reward: jax.Array
    value: jax.Array
    visits: jax.Array
    mask: jax.Array

    @property
    def policy(self) -> jax.Array:
        return visit_distribution(self.visits)

    @staticmethod
    def zeros(num_unroll_steps: int, num_actions: int, action_dtype=jnp.int32,
              visit_dtype=jnp.int32) -> OffPolicyTargets:
        """All-zero targets of one position: the template of the replay buffer's fields (which
        stores the actions as ``replay.index_dtype(num_actions)`` and the visits as
        ``replay.count_dtype(simulations)``)."""
        k1 = num_unroll_steps + 1
        return OffPolicyTargets(
            actions=jnp.zeros((k1,), action_dtype), reward=jnp.zeros((k1,), jnp.float32),
            value=jnp.zeros((k1,), jnp.float32), visits=jnp.zeros((k1, num_actions), visit_dtype),
            mask=jnp.zeros((k1,), jnp.bool_))


def clone_rollout(
    env: Any, state: Any, actions: jax.Array, ignore_done: bool = False
) -> tuple[jax.Array, jax.Array]:
    """Replays ``actions [L]`` on a copy of ``state`` (one env). Returns ``(rewards [L], done [L])``:
    the reward of each step to its mover and whether the episode had ended after it.

    ``ignore_done``: the paper's Algorithm 2 as printed, which steps the copy
    ``numberOfUnrollSteps`` times whatever ``done`` says: the episode-end flags are cleared before
    every step, so the env's own dynamics go on past the end (MiniGrid: both moves are wall
    no-ops on the goal, which pays 10 again at every step), and ``done`` comes back all False."""

    def step(s, a):
        if ignore_done:
            s = s.replace(terminated=jnp.zeros_like(s.terminated),
                          truncated=jnp.zeros_like(s.truncated))
        s = env.step(s, a)
        return s, (s.reward, s.done & (not ignore_done))

    _, (rewards, done) = jax.lax.scan(step, state, actions)
    return rewards, done


def offpolicy_targets(
    env: Any,
    state: Any,
    path: GreedyPath,
    key: jax.Array,
    *,
    num_unroll_steps: int,
    td_steps: int,
    discount: float,
    two_player: bool,
    bootstrap: str = "tree",
    past_end: str = "absorb",
) -> OffPolicyTargets:
    """Targets for one position from its (unbatched) greedy ``path`` and env ``state`` at s_t.

    ``bootstrap``: "tree" uses the search's node values, "network" the network's value at each
    node (``path.raw_values``). ``past_end``: "absorb" (after the clone's episode ends, absorbing
    targets; docs/decisions.md, "The clone's episode end") or "continue" (Algorithm 2 as printed:
    the clone ignores ``done``, see :func:`clone_rollout`, and every node of the path keeps its
    targets).
    """
    K = num_unroll_steps
    L = path.actions.shape[0]
    num_actions = path.child_visits.shape[-1]
    rewards, done = clone_rollout(env, state, path.actions, ignore_done=past_end == "continue")
    idx = jnp.arange(L)
    # Terminal node index d: the first step whose successor is terminal (L+1 if none in path).
    hit = done & (idx < path.lengths)
    terminal = jnp.where(jnp.any(hit), jnp.argmax(hit) + 1, L + 1)
    n_eff = jnp.minimum(path.lengths, terminal)
    nodes = jnp.arange(L + 1)
    values = path.node_values if bootstrap == "tree" else path.raw_values
    values = jnp.where((nodes >= terminal) | (nodes > n_eff), 0.0, values)
    rewards = jnp.where(idx < n_eff, rewards, 0.0)
    z = greedy_value_targets(rewards[None], values[None], n_eff[None], td_steps=td_steps,
                             discount=discount, alternate_sign=two_player)[0]
    k = jnp.arange(K + 1)
    real = k <= n_eff
    live = real & (k < terminal)  # a node with a meaningful visit distribution
    visits = jnp.where(live[:, None], path.child_visits[: K + 1], 0)  # else pi^k is uniform
    random_actions = jax.random.randint(key, (K + 1,), 0, num_actions)
    greedy = jnp.concatenate([jnp.zeros((1,), jnp.int32), path.actions[:K]])
    actions = jnp.where((k >= 1) & (k <= n_eff), greedy, random_actions).at[0].set(0)
    reward = jnp.concatenate([jnp.zeros((1,)), rewards[:K]])
    return OffPolicyTargets(
        actions=actions.astype(jnp.int32), reward=reward, value=jnp.where(real, z[: K + 1], 0.0),
        visits=visits.astype(jnp.int32), mask=real,
    )
