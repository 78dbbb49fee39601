import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from offzero.networks import MuZeroNet, ResNetMuZeroNet, TorchConv, conv_taps, normalize_hidden


def test_normalize_constant_vector_adds_epsilon():
    s = jnp.full((2, 5), 3.0)
    np.testing.assert_array_equal(normalize_hidden(s), jnp.zeros((2, 5)))
    tiny = jnp.array([[0.0, 5e-6, 0.0]])  # scale 5e-6 < 1e-5 -> scale + 1e-5
    np.testing.assert_allclose(normalize_hidden(tiny), [[0.0, 5e-6 / 1.5e-5, 0.0]], rtol=1e-5)
    s = jnp.array([[1.0, 3.0, 2.0]])
    np.testing.assert_allclose(normalize_hidden(s), [[0.0, 1.0, 0.5]])


def test_shapes_init_and_reward_head_reads_raw_state():
    net = MuZeroNet(num_actions=2, encoding_size=8, support_size=10)
    params = net.init(jax.random.PRNGKey(0), jnp.zeros((1, 4)), jnp.zeros((1,), jnp.int32))
    w = params["params"]["representation_net"]["TorchDense_0"]["kernel"]
    assert w.shape == (4, 8) and float(jnp.max(jnp.abs(w))) <= 0.5  # U(-1/sqrt(4), 1/sqrt(4))
    b = params["params"]["representation_net"]["TorchDense_0"]["bias"]
    assert float(jnp.max(jnp.abs(b))) > 0  # biases are not zero-initialised (torch default)
    obs = jax.random.normal(jax.random.PRNGKey(1), (3, 4))
    s = net.apply(params, obs, method=MuZeroNet.represent)
    assert s.shape == (3, 8)
    np.testing.assert_allclose(s.min(-1), 0.0, atol=1e-6)
    np.testing.assert_allclose(s.max(-1), 1.0, atol=1e-6)
    s2, reward_logits, raw = net.apply(params, s, jnp.array([0, 1, 1]), method=MuZeroNet.dynamics)
    assert s2.shape == (3, 8) and reward_logits.shape == (3, 21)
    direct = net.apply(params, raw, method=lambda m, x: m.reward_net(x))
    np.testing.assert_allclose(reward_logits, direct, rtol=1e-6)
    p, v = net.apply(params, s2, method=MuZeroNet.predict)
    assert p.shape == (3, 2) and v.shape == (3, 21)


@pytest.mark.parametrize("shape,kernel", [((2, 3, 3, 5), 3), ((2, 1, 6, 4), 3), ((2, 4, 2, 3), 3),
                                          ((3, 3, 3, 16), 1)])
def test_dense_convolution_equals_xla_convolution(shape, kernel):
    x = jax.random.normal(jax.random.PRNGKey(0), shape)
    conv = TorchConv(7, kernel=kernel)
    params = conv.init(jax.random.PRNGKey(1), x)
    w = params["params"]["kernel"]
    assert w.shape == (kernel, kernel, shape[-1], 7)
    bound = 1.0 / np.sqrt(shape[-1] * kernel * kernel)  # torch Conv2d: U(-1/sqrt(fan_in), ...)
    assert float(jnp.max(jnp.abs(w))) <= bound
    want = jax.lax.conv_general_dilated(x, w, (1, 1), "SAME",
                                        dimension_numbers=("NHWC", "HWIO", "NHWC"))
    want = want + params["params"]["bias"].reshape(1, 1, 1, -1)
    np.testing.assert_allclose(conv.apply(params, x), want, atol=1e-5)


def test_conv_taps_by_hand():
    taps = conv_taps(3, 1, 2)  # a 1 x 2 board: cells 0, 1
    # the centre tap links each cell to itself, the right tap (0-based b=2) cell 1 -> cell 0
    np.testing.assert_array_equal(taps[1, 1], np.eye(2))
    np.testing.assert_array_equal(taps[1, 2], [[0, 0], [1, 0]])
    np.testing.assert_array_equal(taps[1, 0], [[0, 1], [0, 0]])
    assert taps[0].sum() == 0 and taps[2].sum() == 0  # rows above and below are off the board


def test_resnet_shapes_channel_normalisation_and_action_plane():
    net = ResNetMuZeroNet(num_actions=9, support_size=1, observation_shape=(3, 3, 3))
    params = net.init(jax.random.PRNGKey(0), jnp.zeros((1, 3, 3, 3)), jnp.zeros((1,), jnp.int32))
    obs = jax.random.bernoulli(jax.random.PRNGKey(1), 0.4, (4, 3, 3, 3)).astype(jnp.float32)
    s = net.apply(params, obs, method="represent")
    assert s.shape == (4, 3 * 3 * 16)
    planes = s.reshape(4, 3, 3, 16)
    lo, hi = planes.min(axis=(1, 2)), planes.max(axis=(1, 2))
    live = hi > 1e-3  # channels that are not constant over the board are scaled to [0, 1]
    np.testing.assert_allclose(lo, 0.0, atol=1e-6)
    np.testing.assert_allclose(hi[live], 1.0, atol=1e-5)
    s2, reward_logits, raw = net.apply(params, s, jnp.array([0, 3, 5, 8]), method="dynamics")
    assert s2.shape == s.shape and reward_logits.shape == (4, 3) and raw.shape == s.shape
    # the reward head reads the un-normalised state, as in the fully connected model
    direct = net.apply(params, raw.reshape(4, 3, 3, 16),
                       method=lambda m, x: m.reward_net(m.reward_conv(x).reshape(4, -1)))
    np.testing.assert_allclose(reward_logits, direct, rtol=1e-5, atol=1e-6)
    # different actions from the same state give different next states (the action plane)
    same = jnp.repeat(s[:1], 2, axis=0)
    a, _, _ = net.apply(params, same, jnp.array([0, 8]), method="dynamics")
    assert not np.allclose(a[0], a[1])
    p, v = net.apply(params, s2, method="predict")
    assert p.shape == (4, 9) and v.shape == (4, 3)
    # a flat observation (Cartpole) is one 1 x D plane
    flat = ResNetMuZeroNet(num_actions=2, support_size=10, observation_shape=(4,), channels=4)
    fp = flat.init(jax.random.PRNGKey(0), jnp.zeros((1, 4)), jnp.zeros((1,), jnp.int32))
    assert flat.apply(fp, jnp.ones((2, 4)), method="represent").shape == (2, 16)


@pytest.mark.parametrize("action_plane", ["scalar", "onehot"])
def test_resnet_action_plane(action_plane):
    """Dynamics' first convolution sees the hidden state and one plane for the action:
    ``action / A`` everywhere (muzero-general) or 1 on the action's cell (onehot)."""
    net = ResNetMuZeroNet(num_actions=9, support_size=1, observation_shape=(3, 3, 3),
                          action_plane=action_plane)
    params = net.init(jax.random.PRNGKey(0), jnp.zeros((1, 3, 3, 3)), jnp.zeros((1,), jnp.int32))
    s = jax.random.uniform(jax.random.PRNGKey(1), (2, 3 * 3 * 16))
    seen = []

    def record(next_fun, args, kwargs, context):
        if context.module.name == "dynamics_conv":
            seen.append(args[0])
        return next_fun(*args, **kwargs)

    with nn.intercept_methods(record):
        net.apply(params, s, jnp.array([4, 6]), method="dynamics")
    (x,) = seen
    assert x.shape == (2, 3, 3, 17)
    np.testing.assert_array_equal(x[..., :16], s.reshape(2, 3, 3, 16))
    if action_plane == "scalar":
        np.testing.assert_allclose(x[0, ..., 16], np.full((3, 3), 4 / 9), rtol=1e-6)
        np.testing.assert_allclose(x[1, ..., 16], np.full((3, 3), 6 / 9), rtol=1e-6)
    else:
        np.testing.assert_array_equal(x[0, ..., 16], [[0, 0, 0], [0, 1, 0], [0, 0, 0]])
        np.testing.assert_array_equal(x[1, ..., 16], [[0, 0, 0], [0, 0, 0], [1, 0, 0]])


def test_resnet_batch_norm_running_averages_outside_training_batch_stats_inside():
    from offzero.loss import apply_train, unroll, unroll_train

    net = ResNetMuZeroNet(num_actions=9, support_size=1, observation_shape=(3, 3, 3), channels=4,
                          reduced_channels=2, batch_norm=True)
    variables = net.init(jax.random.PRNGKey(0), jnp.zeros((1, 3, 3, 3)), jnp.zeros((1,), jnp.int32))
    # 2 + 2 per block in each of represent, dynamics, predict: 8 BatchNorms, torch's init
    stats = variables["batch_stats"]
    assert len(jax.tree.leaves(stats)) == 2 * 8
    obs = jax.random.bernoulli(jax.random.PRNGKey(1), 0.4, (6, 3, 3, 3)).astype(jnp.float32)
    s = net.apply(variables, obs, method="represent")
    # outside training: running averages, so a sample's output does not depend on its batch
    np.testing.assert_allclose(net.apply(variables, obs[:2], method="represent"), s[:2], atol=1e-6)
    # training mode: batch statistics (the output depends on the batch) and updated averages
    s_train, new = apply_train(net, variables, obs, method="represent")
    s_train2, _ = apply_train(net, variables, obs[:2], method="represent")
    assert not np.allclose(s_train2, s_train[:2], atol=1e-4)
    mean = new["batch_stats"]["represent_bn"]["mean"]
    assert float(jnp.max(jnp.abs(mean))) > 0  # was 0: moved by 0.1 x the batch mean
    x = jnp.transpose(obs, (0, 2, 3, 1))
    conv = net.apply(variables, x, method=lambda m, y: m.represent_conv(y))
    np.testing.assert_allclose(mean, 0.1 * conv.mean(axis=(0, 1, 2)), rtol=1e-5, atol=1e-7)
    assert set(new) == {"params", "batch_stats"}
    # the training unroll threads the averages through K dynamics steps
    actions = jnp.array([[0, 1, 2], [3, 4, 5], [6, 7, 8], [0, 0, 0], [1, 1, 1], [2, 2, 2]])
    out, after = unroll_train(net, new, s_train, actions)
    assert out.value_logits.shape == (6, 3, 3)
    before = new["batch_stats"]["dynamics_bn"]["mean"]
    assert not np.allclose(after["batch_stats"]["dynamics_bn"]["mean"], before)
    # a net without BatchNorm: unroll_train is exactly unroll, variables unchanged
    fc = MuZeroNet(num_actions=9, encoding_size=8, support_size=1)
    fp = fc.init(jax.random.PRNGKey(0), jnp.zeros((1, 27)), jnp.zeros((1,), jnp.int32))
    s0 = fc.apply(fp, obs.reshape(6, -1), method="represent")
    out_fc, same = unroll_train(fc, fp, s0, actions)
    assert same is fp
    for a, b in zip(out_fc, unroll(fc, fp, s0, actions), strict=True):
        np.testing.assert_array_equal(a, b)
