"""muzero-general's MuZero networks in flax: the fully connected model
(``MuZeroFullyConnectedNetwork``) and its residual model (``MuZeroResidualNetwork``).

Both expose three pure functions over a flat parameter tree (call them by name,
``net.apply(params, x, method="represent")``), with the hidden state always flat ``[B, E]``:

* ``represent(obs [B, *obs_shape]) -> s [B, E]`` (min-max normalised hidden state),
* ``dynamics(s [B, E], a [B]) -> (s' [B, E], reward_logits [B, F], raw [B, E])``; the reward head
  reads the *un-normalised* next state, as in muzero-general,
* ``predict(s [B, E]) -> (policy_logits [B, A], value_logits [B, F])``,

with F = 2 * support_size + 1. Layers are initialised as PyTorch's ``nn.Linear`` and
``nn.Conv2d`` (weights and biases ~ U(-1/sqrt(fan_in), 1/sqrt(fan_in))), since that is what the
paper's code trained.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from offzero.config import Config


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


def normalize_hidden(s: jax.Array, axis: int | tuple[int, ...] = -1) -> jax.Array:
    """Per-sample min-max scaling to [0, 1] over ``axis``; 1e-5 is *added* to scales below 1e-5
    (muzero-general's ``representation`` and ``dynamics``). The residual model scales each
    channel over the board (``axis=(1, 2)``)."""
    lo = jnp.min(s, axis=axis, keepdims=True)
    scale = jnp.max(s, axis=axis, keepdims=True) - lo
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


def conv_taps(k: int, h: int, w: int) -> np.ndarray:
    """``[k, k, h*w, h*w]`` 0/1: tap (a, b) links input cell (y', x') to output cell (y, x) when
    y' = y + a - k//2 and x' = x + b - k//2 (zero padding: taps off the board link nothing)."""
    p = k // 2
    taps = np.zeros((k, k, h * w, h * w), np.float32)
    for a in range(k):
        for b in range(k):
            for y in range(h):
                for x in range(w):
                    yi, xi = y + a - p, x + b - p
                    if 0 <= yi < h and 0 <= xi < w:
                        taps[a, b, yi * w + xi, y * w + x] = 1.0
    return taps


class TorchConv(nn.Module):
    """k x k convolution (odd k, stride 1, zero "same" padding) on ``[B, H, W, C]``, with
    PyTorch's ``nn.Conv2d`` initialisation (fan_in = C k k).

    The boards here are a few cells (TicTacToe 3 x 3), so a k > 1 convolution is applied as the
    equivalent dense ``[H*W*C, H*W*F]`` matrix, built from the kernel on every call: one plain
    matmul, which on CPU is 2-3x faster than XLA's (vmapped, i.e. grouped) convolution or an
    im2col matmul at these sizes. The parameters are still the k x k kernel."""

    features: int
    kernel: int = 3
    use_bias: bool = True

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        k, (n, h, w, c) = self.kernel, x.shape
        bound = 1.0 / jnp.sqrt(c * k * k)
        init = lambda key, shape: jax.random.uniform(key, shape, jnp.float32, -bound, bound)
        kernel = self.param("kernel", init, (k, k, c, self.features))
        if k == 1:  # a 1x1 convolution is the same matmul at every cell
            y = x @ kernel.reshape(c, self.features)
        else:
            dense = jnp.einsum("abYX,abcd->YcXd", conv_taps(k, h, w), kernel)
            y = x.reshape(n, h * w * c) @ dense.reshape(h * w * c, h * w * self.features)
            y = y.reshape(n, h, w, self.features)
        if self.use_bias:
            y = y + self.param("bias", init, (self.features,)).reshape(1, 1, 1, -1)
        return y


class ResidualBlock(nn.Module):
    """conv3x3 - [BN] - ReLU - conv3x3 - [BN], plus the input, then ReLU (muzero-general's
    ``ResidualBlock``; its BatchNorm layers only with ``batch_norm``)."""

    channels: int
    batch_norm: bool = False
    train: bool = False

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        bn = lambda y: torch_batch_norm(self.train)(y) if self.batch_norm else y
        out = nn.relu(bn(TorchConv(self.channels, use_bias=False)(x)))
        out = bn(TorchConv(self.channels, use_bias=False)(out))
        return nn.relu(out + x)


def torch_batch_norm(train: bool) -> nn.BatchNorm:
    """PyTorch's ``BatchNorm2d`` defaults on ``[B, H, W, C]``: statistics over batch and board,
    running averages with torch momentum 0.1 (flax momentum 0.9), eps 1e-5, scale 1, bias 0."""
    return nn.BatchNorm(use_running_average=not train, momentum=0.9, epsilon=1e-5)


class ResNetMuZeroNet(nn.Module):
    """muzero-general's residual model ("resnet", ``downsample`` off), the code's default
    network for TicTacToe (its ``games/tictactoe.py``: 1 block, 16 channels, reduced channels 16,
    head layers [8]).

    Observations ``[C, H, W]`` are used as planes; flat ones ``[D]`` as one plane of 1 x D, as
    muzero-general shapes Cartpole and the grid. The hidden state is ``[H, W, channels]``,
    min-max scaled per channel over the board, and passed around flat as ``[B, H*W*channels]``.
    The action enters dynamics as one extra plane: filled with ``action / num_actions``
    (``action_plane="scalar"``, muzero-general's), or 1 on the action's cell and 0 elsewhere
    (``"onehot"``, the MuZero paper's encoding of a board move; needs ``num_actions = H * W``).

    ``batch_norm``: muzero-general's BatchNorm after every 3x3 convolution. The variables then
    hold a ``batch_stats`` collection beside ``params``. Every method uses the running averages
    (self-play, searches, bootstrap values), except on ``net.clone(train=True)``, which
    normalises by the batch and must be applied with ``mutable=["batch_stats"]`` (the trainer's
    unroll, :func:`offzero.loss.apply_train`). Without it (the default) the
    variables are one pure parameter tree.
    """

    num_actions: int
    support_size: int
    observation_shape: Sequence[int]
    blocks: int = 1
    channels: int = 16
    reduced_channels: int = 16
    head_layers: Sequence[int] = (8,)
    batch_norm: bool = False
    action_plane: str = "scalar"  # scalar | onehot
    train: bool = False

    def setup(self):
        full = 2 * self.support_size + 1
        block = lambda: ResidualBlock(self.channels, self.batch_norm, self.train)
        if self.batch_norm:
            self.represent_bn = torch_batch_norm(self.train)
            self.dynamics_bn = torch_batch_norm(self.train)
        self.represent_conv = TorchConv(self.channels, use_bias=False)
        self.represent_blocks = [block() for _ in range(self.blocks)]
        self.dynamics_conv = TorchConv(self.channels, use_bias=False)
        self.dynamics_blocks = [block() for _ in range(self.blocks)]
        self.reward_conv = TorchConv(self.reduced_channels, kernel=1)
        self.reward_net = MLP(self.head_layers, full)
        self.predict_blocks = [block() for _ in range(self.blocks)]
        self.value_conv = TorchConv(self.reduced_channels, kernel=1)
        self.value_net = MLP(self.head_layers, full)
        self.policy_conv = TorchConv(self.reduced_channels, kernel=1)
        self.policy_net = MLP(self.head_layers, self.num_actions)

    @property
    def board(self) -> tuple[int, int]:
        shape = tuple(self.observation_shape)
        return (shape[1], shape[2]) if len(shape) == 3 else (1, math.prod(shape))

    def _planes(self, s: jax.Array) -> jax.Array:
        return s.reshape(s.shape[0], *self.board, self.channels)

    def represent(self, obs: jax.Array) -> jax.Array:
        obs = obs.astype(jnp.float32)
        if obs.ndim == 4:  # [B, C, H, W] -> [B, H, W, C]
            x = jnp.transpose(obs, (0, 2, 3, 1))
        else:
            x = obs.reshape(obs.shape[0], *self.board, 1)
        x = self.represent_conv(x)
        x = nn.relu(self.represent_bn(x) if self.batch_norm else x)
        for block in self.represent_blocks:
            x = block(x)
        return normalize_hidden(x, axis=(1, 2)).reshape(x.shape[0], -1)

    def dynamics(self, s: jax.Array, action: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        x = self._planes(s)
        if self.action_plane == "onehot":
            if self.num_actions != math.prod(self.board):
                raise ValueError(f"action_plane='onehot' needs one action per cell of the "
                                 f"{self.board} board, not {self.num_actions} actions")
            plane = jax.nn.one_hot(action, self.num_actions).reshape(*x.shape[:3], 1)
        else:
            plane = jnp.broadcast_to(
                (action.astype(jnp.float32) / self.num_actions)[:, None, None, None],
                (*x.shape[:3], 1))
        x = self.dynamics_conv(jnp.concatenate([x, plane], axis=-1))
        x = nn.relu(self.dynamics_bn(x) if self.batch_norm else x)
        for block in self.dynamics_blocks:
            x = block(x)
        reward_logits = self.reward_net(self.reward_conv(x).reshape(x.shape[0], -1))
        raw = x.reshape(x.shape[0], -1)
        return normalize_hidden(x, axis=(1, 2)).reshape(x.shape[0], -1), reward_logits, raw

    def predict(self, s: jax.Array) -> tuple[jax.Array, jax.Array]:
        x = self._planes(s)
        for block in self.predict_blocks:
            x = block(x)
        flat = lambda y: y.reshape(y.shape[0], -1)
        return self.policy_net(flat(self.policy_conv(x))), self.value_net(flat(self.value_conv(x)))

    def __call__(self, obs: jax.Array, action: jax.Array):
        """Touches every sub-network (used once, to initialise parameters)."""
        s = self.represent(obs)
        s_next, reward_logits, _ = self.dynamics(s, action)
        return self.predict(s_next), reward_logits


Network = MuZeroNet | ResNetMuZeroNet


def make_network(cfg: Config, num_actions: int, observation_shape: tuple[int, ...]) -> Network:
    """The fully connected model (``network=fc``) or the residual one (``network=resnet``,
    which needs the env's ``observation_shape``)."""
    if cfg.network == "resnet":
        return ResNetMuZeroNet(
            num_actions=num_actions,
            support_size=cfg.support_size,
            observation_shape=tuple(observation_shape),
            blocks=cfg.resnet_blocks,
            channels=cfg.resnet_channels,
            reduced_channels=cfg.resnet_reduced_channels,
            head_layers=tuple(cfg.resnet_head_layers),
            batch_norm=cfg.resnet_batch_norm,
            action_plane=cfg.resnet_action_plane,
        )
    return MuZeroNet(
        num_actions=num_actions,
        encoding_size=cfg.encoding_size,
        support_size=cfg.support_size,
        representation_layers=tuple(cfg.representation_layers),
        dynamics_layers=tuple(cfg.dynamics_layers),
        reward_layers=tuple(cfg.reward_layers),
        value_layers=tuple(cfg.value_layers),
        policy_layers=tuple(cfg.policy_layers),
    )
