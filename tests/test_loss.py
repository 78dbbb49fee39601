import jax
import jax.numpy as jnp
import numpy as np

from offzero.loss import normalise_weights, scale_gradient, trajectory_loss, unroll
from offzero.networks import MuZeroNet


def test_scale_gradient_forward_identity_backward_scaled():
    x = jnp.array([1.0, -2.0])
    np.testing.assert_array_equal(scale_gradient(x, 0.5), x)
    g = jax.grad(lambda y: jnp.sum(scale_gradient(y, 0.25) ** 2))(x)
    np.testing.assert_allclose(g, 0.25 * 2 * x)


def test_normalise_weights_and_zero_guard():
    np.testing.assert_allclose(normalise_weights(jnp.array([1.0, 1.0, 1.0, 0.0])), [0.5, 1, 0.5, 0])
    np.testing.assert_allclose(normalise_weights(jnp.array([0.0, 1.0, 1.0, 0.0])), [0, 1, 1, 0])
    np.testing.assert_array_equal(normalise_weights(jnp.zeros(4)), jnp.zeros(4))


def test_trajectory_loss_known_values_and_gradient_scale():
    B, K, A, S = 2, 3, 2, 2
    F = 2 * S + 1
    out_logits = dict(
        policy_logits=jnp.zeros((B, K + 1, A)), value_logits=jnp.zeros((B, K + 1, F)),
        reward_logits=jnp.zeros((B, K + 1, F)))
    from offzero.loss import Unroll

    out = Unroll(**out_logits)
    value_t = jnp.zeros((B, K + 1))
    reward_t = jnp.ones((B, K + 1))
    policy_t = jnp.full((B, K + 1, A), 0.5)
    res = trajectory_loss(out, value_t, reward_t, policy_t, jnp.array([1.0, 3.0]),
                          support_size=S, value_loss_weight=0.25)
    ce_uniform = np.log(F)  # uniform logits: CE = log(F) for any target distribution
    np.testing.assert_allclose(res.value_ce, (K + 1) * ce_uniform, rtol=1e-6)
    np.testing.assert_allclose(res.reward_ce, K * ce_uniform, rtol=1e-6)  # k = 0 skipped
    np.testing.assert_allclose(res.policy_ce, (K + 1) * np.log(A), rtol=1e-6)
    np.testing.assert_allclose(res.value, K * ce_uniform + 0.25 * (K + 1) * ce_uniform, rtol=1e-6)

    def total(v_logits):
        o = Unroll(out.policy_logits, v_logits, out.reward_logits)
        r = trajectory_loss(o, value_t, reward_t, policy_t, jnp.array([1.0, 3.0]),
                            support_size=S, value_loss_weight=1.0)
        return jnp.sum(r.value)

    g = jax.grad(total)(out.value_logits)
    # gradient of step k >= 1 divided by grad_scale (1 for sample 0, 3 for sample 1); k = 0 not
    np.testing.assert_allclose(g[1, 1:], g[0, 1:] / 3.0, rtol=1e-6)
    np.testing.assert_allclose(g[1, 0], g[0, 0], rtol=1e-6)


def test_unroll_shapes_and_hidden_gradient_halved():
    net = MuZeroNet(num_actions=2, encoding_size=4, support_size=3)
    params = net.init(jax.random.PRNGKey(0), jnp.zeros((1, 3)), jnp.zeros((1,), jnp.int32))
    s0 = net.apply(params, jnp.ones((2, 3)), method=MuZeroNet.represent)
    actions = jnp.array([[0, 1, 0], [0, 0, 1]])
    out = unroll(net, params, s0, actions)
    assert out.policy_logits.shape == (2, 3, 2) and out.value_logits.shape == (2, 3, 7)
    np.testing.assert_array_equal(out.reward_logits[:, 0], 0.0)


def test_unroll_halves_the_hidden_state_gradient_at_every_step(monkeypatch):
    """Through k dynamics steps the gradient reaching s0 from step k's prediction is 0.5**k of
    the unscaled one, and from step k's reward (read before that step's halving) 0.5**(k-1)."""
    from offzero import loss

    net = MuZeroNet(num_actions=2, encoding_size=4, support_size=3)
    params = net.init(jax.random.PRNGKey(0), jnp.zeros((1, 3)), jnp.zeros((1,), jnp.int32))
    s0 = net.apply(params, jnp.ones((2, 3)) * jnp.array([[0.3], [-0.7]]), method=MuZeroNet.represent)
    actions = jnp.array([[0, 1, 0], [0, 0, 1]])
    probe = jax.random.normal(jax.random.PRNGKey(1), (1, 7))

    def grads():
        out = {}
        for k in (1, 2):
            for name in ("value_logits", "reward_logits"):
                def f(s, k=k, name=name):
                    return jnp.sum(getattr(unroll(net, params, s, actions), name)[:, k] * probe)

                out[name, k] = jax.grad(f)(s0)
        return out

    scaled = grads()
    monkeypatch.setattr(loss, "scale_gradient", lambda x, scale: x)
    plain = grads()
    for (name, k), g in scaled.items():
        factor = 0.5 ** (k if name == "value_logits" else k - 1)
        assert float(jnp.abs(plain[name, k]).max()) > 1e-6, (name, k)  # a gradient to compare
        np.testing.assert_allclose(g, factor * plain[name, k], rtol=1e-5, atol=1e-7, err_msg=f"{name} {k}")
