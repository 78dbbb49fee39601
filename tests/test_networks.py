import jax
import jax.numpy as jnp
import numpy as np

from offzero.networks import MuZeroNet, normalize_hidden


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
