"""n-step returns on the arrays of one stored game (muzero-general ``compute_target_value``).

A leaf module: the replay buffer uses it for the initial priorities of a finished game and
:mod:`offzero.targets` for the value targets of sampled positions. The two-player sign convention
is muzero-general's corrected one (docs/decisions.md, "Two-player value signs").
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def n_step_value(
    rewards: jax.Array,
    to_play: jax.Array,
    length: jax.Array,
    j: jax.Array,
    bootstrap_value: jax.Array,
    *,
    td_steps: int,
    discount: float | jax.Array,
    two_player: bool,
    legacy_sign: bool = False,
) -> jax.Array:
    """The value target ``z_j`` of position ``j`` of one game (muzero-general ``compute_target_value``).

    Args:
      rewards: ``[T]`` ``rewards[t]`` earned by ``to_play[t]`` for the move at ``t``.
      to_play: ``[T+1]`` player to move at each position.
      length: ``[]`` int, number of moves ``T_g`` of the game.
      j: ``[]`` int, the position (any value >= 0; ``j >= T_g`` gives 0).
      bootstrap_value: ``[]`` value of position ``j + td_steps`` from ``to_play[j+td_steps]``'s
        view; used only if ``j + td_steps < T_g``.
      td_steps: static n of the n-step return.
      discount: gamma, a float or ``[]`` array.
      two_player: static; if False all signs are +.
      legacy_sign: static; paper-era reward sign (muzero-general before its sign fix; wrong), + iff
        ``to_play[j] == to_play[j+1+i]``. For ablation only.

    Returns:
      ``[]`` float32 ``z_j``.
    """
    max_len = rewards.shape[0]
    i = jnp.arange(td_steps)
    move = j + i  # reward_history[j+1+i] = rewards[j+i], earned by to_play[j+i]
    gamma = jnp.asarray(discount, jnp.float32)
    powers = gamma ** i.astype(jnp.float32)
    r = rewards[jnp.clip(move, 0, max_len - 1)]
    boot_pos = j + td_steps
    if two_player:
        me = to_play[jnp.clip(j, 0, max_len)]
        mover = to_play[jnp.clip(move + int(legacy_sign), 0, max_len)]
        reward_sign = jnp.where(mover == me, 1.0, -1.0)
        boot_sign = jnp.where(to_play[jnp.clip(boot_pos, 0, max_len)] == me, 1.0, -1.0)
    else:
        reward_sign = jnp.ones_like(powers)
        boot_sign = jnp.float32(1.0)
    reward_term = jnp.sum(jnp.where(move < length, reward_sign * powers * r, 0.0))
    boot = gamma ** jnp.float32(td_steps) * boot_sign * bootstrap_value
    return reward_term + jnp.where(boot_pos < length, boot, 0.0)
