"""The MuZero unroll and its losses (muzero-general's ``Trainer.update_weights``), with the paper's
four-way weighting (section 3.2; docs/decisions.md, "Combined loss").

Per sample, one trajectory of K+1 predictions gives a *value* loss (reward cross-entropy for
k >= 1 plus ``value_loss_weight`` * value cross-entropy) and a *policy* loss (policy
cross-entropy). The paper mixes a real (on-policy) and a simulated (greedy-path) trajectory:

    l = alpha' l_value_real + beta' l_policy_real + gamma' l_value_sim + delta' l_policy_sim

with alpha' = alpha / (alpha + gamma), gamma' = gamma / (alpha + gamma), and beta', delta' alike.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from offzero.networks import Network
from offzero.support import scalar_to_support, support_to_scalar


def scale_gradient(x: jax.Array, scale: jax.Array | float) -> jax.Array:
    """Identity in the forward pass; multiplies the gradient by ``scale`` (muzero-general hooks)."""
    return x * scale + jax.lax.stop_gradient(x * (1.0 - scale))


class Unroll(NamedTuple):
    policy_logits: jax.Array  # [B, K+1, A]
    value_logits: jax.Array  # [B, K+1, F]
    reward_logits: jax.Array  # [B, K+1, F]; entry k = 0 is unused


def unroll(net: Network, params, s0: jax.Array, actions: jax.Array) -> Unroll:
    """Unrolls dynamics from ``s0 [B, E]`` with ``actions[:, k]`` feeding step k >= 1.

    The normalised hidden state's gradient is halved between steps; the reward head reads the
    un-normalised state and is not scaled (muzero-general's ``update_weights`` hook on the hidden state).
    """
    p0, v0 = net.apply(params, s0, method="predict")

    def step(s, a):
        s_next, reward_logits, _ = net.apply(params, s, a, method="dynamics")
        s_next = scale_gradient(s_next, 0.5)
        p, v = net.apply(params, s_next, method="predict")
        return s_next, (p, v, reward_logits)

    _, steps = jax.lax.scan(step, s0, jnp.swapaxes(actions[:, 1:], 0, 1))
    return _assemble(p0, v0, steps)


def _assemble(p0: jax.Array, v0: jax.Array, steps: tuple) -> Unroll:
    """The root's prediction and the scanned steps' ``(p, v, r)`` (step-major) as an Unroll."""
    p, v, r = (jnp.swapaxes(x, 0, 1) for x in steps)
    return Unroll(
        policy_logits=jnp.concatenate([p0[:, None], p], axis=1),
        value_logits=jnp.concatenate([v0[:, None], v], axis=1),
        reward_logits=jnp.concatenate([jnp.zeros_like(r[:, :1]), r], axis=1),
    )


def apply_train(net: Network, variables, *args, method: str):
    """``net.apply`` in training mode: a net with BatchNorm (a ``batch_stats`` collection)
    normalises by the batch and returns its updated running averages, as muzero-general's
    trainer does in ``model.train()``. Returns ``(output, variables)``; a net without batch
    statistics is applied as is and its variables come back unchanged."""
    if "batch_stats" not in variables:
        return net.apply(variables, *args, method=method), variables
    out, new = net.clone(train=True).apply(variables, *args, method=method, mutable=["batch_stats"])
    return out, {**variables, **new}


def unroll_train(net: Network, variables, s0: jax.Array, actions: jax.Array) -> tuple[Unroll, dict]:
    """:func:`unroll` in training mode (see :func:`apply_train`): every prediction and dynamics
    step normalises by the batch and updates the running averages in turn. Returns the unroll
    and the variables with the updated ``batch_stats``; without them, exactly :func:`unroll`."""
    if "batch_stats" not in variables:
        return unroll(net, variables, s0, actions), variables
    params = {k: v for k, v in variables.items() if k != "batch_stats"}
    (p0, v0), variables = apply_train(net, variables, s0, method="predict")

    def step(carry, a):
        s, stats = carry
        (s_next, reward_logits, _), v = apply_train(net, {**params, "batch_stats": stats}, s, a,
                                                    method="dynamics")
        s_next = scale_gradient(s_next, 0.5)
        (p, val), v = apply_train(net, v, s_next, method="predict")
        return (s_next, v["batch_stats"]), (p, val, reward_logits)

    (_, stats), steps = jax.lax.scan(step, (s0, variables["batch_stats"]),
                                     jnp.swapaxes(actions[:, 1:], 0, 1))
    return _assemble(p0, v0, steps), {**params, "batch_stats": stats}


def cross_entropy(target: jax.Array, logits: jax.Array) -> jax.Array:
    return -jnp.sum(target * jax.nn.log_softmax(logits, axis=-1), axis=-1)


class TrajectoryLoss(NamedTuple):
    value: jax.Array  # [B] reward + weighted value loss, gradient-scaled (for the optimiser)
    policy: jax.Array  # [B] policy loss, gradient-scaled
    value_ce: jax.Array  # [B] unscaled sum over k of the value cross-entropy (for logging)
    reward_ce: jax.Array  # [B] unscaled sum over k >= 1 of the reward cross-entropy
    policy_ce: jax.Array  # [B] unscaled sum over k of the policy cross-entropy
    predicted_values: jax.Array  # [B, K+1] scalar values, for priorities


def trajectory_loss(
    out: Unroll,
    value_target: jax.Array,
    reward_target: jax.Array,
    policy_target: jax.Array,
    grad_scale: jax.Array,
    *,
    support_size: int,
    value_loss_weight: float,
) -> TrajectoryLoss:
    """Losses of one unroll against ``[B, K+1]`` scalar targets and ``[B, K+1, A]`` policies.

    Steps k >= 1 have their gradient divided by ``grad_scale [B]`` (muzero-general's
    ``gradient_scale_batch``); the step-0 reward loss is skipped.
    """
    k = jnp.arange(value_target.shape[1])
    value_ce = cross_entropy(scalar_to_support(value_target, support_size), out.value_logits)
    reward_ce = cross_entropy(scalar_to_support(reward_target, support_size), out.reward_logits)
    reward_ce = jnp.where(k >= 1, reward_ce, 0.0)
    policy_ce = cross_entropy(policy_target, out.policy_logits)
    scale = jnp.where(k >= 1, 1.0 / grad_scale[:, None], 1.0)
    value = jnp.sum(scale_gradient(reward_ce + value_loss_weight * value_ce, scale), axis=1)
    policy = jnp.sum(scale_gradient(policy_ce, scale), axis=1)
    return TrajectoryLoss(
        value=value,
        policy=policy,
        value_ce=jnp.sum(value_ce, axis=1),
        reward_ce=jnp.sum(reward_ce, axis=1),
        policy_ce=jnp.sum(policy_ce, axis=1),
        predicted_values=support_to_scalar(out.value_logits, support_size),
    )


def normalise_weights(w: jax.Array) -> jax.Array:
    """``[4]`` (alpha, beta, gamma, delta) -> (alpha', beta', gamma', delta'); 0/0 gives 0."""
    alpha, beta, gamma, delta = w[0], w[1], w[2], w[3]
    v = alpha + gamma
    p = beta + delta
    safe = lambda x, d: jnp.where(d > 0, x / jnp.where(d > 0, d, 1.0), 0.0)
    return jnp.stack([safe(alpha, v), safe(beta, p), safe(gamma, v), safe(delta, p)])
