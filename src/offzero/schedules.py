"""Schedules of one run, as pure functions of the train step (usable inside ``jit``).

* the visit-count temperature of self-play (muzero-general's ``visit_softmax_temperature_fn``),
* the learning rate (muzero-general's exponential decay, continuous),
* the loss weights alpha..delta and the paper's decay of gamma (and delta), Table 2.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax

from offzero.config import DECAY_BOUNDARIES, Config, decays, game_of


def temperature_at(cfg: Config, train_step: jax.Array) -> jax.Array:
    """Self-play's visit-count temperature: ``cfg.temperatures[i]`` after the i-th of
    ``cfg.temperature_fractions`` of ``cfg.steps``."""
    bounds = jnp.asarray([f * cfg.steps for f in cfg.temperature_fractions], jnp.float32)
    temps = jnp.asarray(cfg.temperatures, jnp.float32)
    return temps[jnp.sum(train_step >= bounds)]


def lr_schedule(cfg: Config) -> optax.Schedule:
    """``lr_init * lr_decay_rate ** (step / lr_decay_steps)``, continuous (muzero-general's
    ``update_lr``)."""
    return optax.exponential_decay(cfg.lr_init, cfg.lr_decay_steps, cfg.lr_decay_rate)


def decay_mask(cfg: Config) -> jax.Array:
    """``[4]`` 1.0 for the weights that the variant decays (gamma; delta too for decay_vp)."""
    decay_gamma, decay_delta = decays(cfg)
    return jnp.asarray([0.0, 0.0, float(decay_gamma), float(decay_delta)], jnp.float32)


def weights_at(cfg: Config, weights: jax.Array, decay: jax.Array, train_step: jax.Array):
    """(alpha, beta, gamma, delta) at ``train_step``: the entries with ``decay`` = 1 follow the
    game's piecewise-constant schedule x1, x0.5, x0 (the paper's Table 2), an optax schedule
    inside jit. Both arrays are traced, so variants (decaying or not) share one vmapped program."""
    b1, b2 = DECAY_BOUNDARIES[game_of(cfg.env)]
    factor = optax.piecewise_constant_schedule(1.0, {b1: 0.5, b2: 0.0})(train_step)
    return weights * jnp.where(decay > 0, factor, 1.0)
