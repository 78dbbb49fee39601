"""muzero-general's fully connected MuZero network in flax (SPEC §1).

Three pure functions over a flat parameter tree:

* ``represent(obs [B, *obs_shape]) -> s [B, E]`` (min-max normalised hidden state),
* ``dynamics(s [B, E], a [B]) -> (s' [B, E], reward_logits [B, F], raw [B, E])``; the reward head
  reads the *un-normalised* next state, as in muzero-general,
* ``predict(s [B, E]) -> (policy_logits [B, A], value_logits [B, F])``,

with F = 2 * support_size + 1. Layers are initialised as PyTorch's ``nn.Linear`` (weights and
biases ~ U(-1/sqrt(fan_in), 1/sqrt(fan_in))), since that is what the paper's code trained.
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp


class TorchDense(nn.Module):
    """``nn.Dense`` with PyTorch's default initialisation of weights *and* biases."""

    features: int

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        bound = 1.0 / jnp.sqrt(x.shape[-1])
        init = lambda key, shape: jax.random.uniform(key, shape, jnp.float32, -bound, bound)
        kernel = self.param("kernel", init, (x.shape[-1], self.features))
        bias = self.param("bias", init, (self.features,))
        return x @ kernel + jnp.expand_dims(bias, tuple(range(x.ndim - 1)))


class MLP(nn.Module):
    """Linear layers with ELU after every hidden layer and none after the output."""

    hidden: Sequence[int]
    out: int

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for width in self.hidden:
            x = nn.elu(TorchDense(width)(x))
        return TorchDense(self.out)(x)


def normalize_hidden(s: jax.Array) -> jax.Array:
    """Per-sample min-max scaling to [0, 1]; 1e-5 is *added* to scales below 1e-5 (SPEC §1.3)."""
    lo = jnp.min(s, axis=-1, keepdims=True)
    scale = jnp.max(s, axis=-1, keepdims=True) - lo
    scale = jnp.where(scale < 1e-5, scale + 1e-5, scale)
    return (s - lo) / scale


class MuZeroNet(nn.Module):
    """Representation, dynamics and prediction functions of the fully connected model."""

    num_actions: int
    encoding_size: int
    support_size: int
    representation_layers: Sequence[int] = ()
    dynamics_layers: Sequence[int] = (16,)
    reward_layers: Sequence[int] = (16,)
    value_layers: Sequence[int] = (16,)
    policy_layers: Sequence[int] = (16,)

    def setup(self):
        full = 2 * self.support_size + 1
        self.representation_net = MLP(self.representation_layers, self.encoding_size)
        self.dynamics_net = MLP(self.dynamics_layers, self.encoding_size)
        self.reward_net = MLP(self.reward_layers, full)
        self.value_net = MLP(self.value_layers, full)
        self.policy_net = MLP(self.policy_layers, self.num_actions)

    def represent(self, obs: jax.Array) -> jax.Array:
        flat = obs.reshape(obs.shape[0], -1).astype(jnp.float32)
        return normalize_hidden(self.representation_net(flat))

    def dynamics(self, s: jax.Array, action: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        x = jnp.concatenate([s, jax.nn.one_hot(action, self.num_actions)], axis=-1)
        raw = self.dynamics_net(x)
        return normalize_hidden(raw), self.reward_net(raw), raw

    def predict(self, s: jax.Array) -> tuple[jax.Array, jax.Array]:
        return self.policy_net(s), self.value_net(s)

    def __call__(self, obs: jax.Array, action: jax.Array):
        """Touches every sub-network (used once, to initialise parameters)."""
        s = self.represent(obs)
        s_next, reward_logits, _ = self.dynamics(s, action)
        return self.predict(s_next), reward_logits
