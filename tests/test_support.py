import jax
import jax.numpy as jnp
import numpy as np

from offzero.support import h, h_inv, scalar_to_support, support_to_scalar


def test_inverse_of_h_over_range():
    # The maths: exact to 1e-4 (in fact ~1e-12) in float64 over [-300, 300].
    with jax.enable_x64(True):
        x = jnp.linspace(-300.0, 300.0, 60001, dtype=jnp.float64)
        np.testing.assert_allclose(h_inv(h(x)), x, atol=1e-4, rtol=0)
    # In float32 (what training uses) the round trip is within a few ulps: 1e-4 absolute for
    # |x| <= 3, and 1e-6 relative beyond (float32 spacing at 300 is already 3e-5).
    x = jnp.linspace(-300.0, 300.0, 60001)
    np.testing.assert_allclose(h_inv(h(x)), x, rtol=1e-6, atol=1e-4)
    small = jnp.linspace(-3.0, 3.0, 601)
    np.testing.assert_allclose(h_inv(h(small)), small, atol=1e-5, rtol=0)


def test_h_known_values():
    np.testing.assert_allclose(h(jnp.array([1.0, 10.0, 20.0, -1.0])),
                               [0.415214, 2.326625, 3.602576, -0.415214], atol=1e-5)
    np.testing.assert_allclose(h_inv(jnp.array([1.0, 3.0])), [2.9970, 14.8815], atol=1e-2)


def test_scalar_to_support_two_hot():
    p = scalar_to_support(jnp.array([0.0, 3.0, -500.0, 1e4]), 10)
    assert p.shape == (4, 21)
    np.testing.assert_allclose(p.sum(-1), 1.0, atol=1e-6)
    np.testing.assert_allclose(p[0, 10], 1.0)  # 0 -> centre atom
    y = float(h(3.0))  # 1.0029...: mass split between atoms 1 and 2
    np.testing.assert_allclose(p[1, 11], 1 - (y - 1), atol=1e-6)
    np.testing.assert_allclose(p[1, 12], y - 1, atol=1e-6)
    assert p[2, 0] == 1.0 and p[3, 20] == 1.0  # clamped to the ends


def test_support_round_trip():
    x = jnp.array([-250.0, -20.0, -1.5, 0.0, 0.7, 20.0, 259.0])
    logits = jnp.log(scalar_to_support(x, 21) + 1e-12)
    np.testing.assert_allclose(support_to_scalar(logits, 21), x, rtol=1e-3, atol=1e-3)
    # S = 1 (TicTacToe): |x| >~ 3 saturates
    sat = support_to_scalar(jnp.log(scalar_to_support(jnp.array([20.0, -20.0]), 1) + 1e-12), 1)
    np.testing.assert_allclose(sat, [h_inv(1.0), -h_inv(1.0)], rtol=1e-3)
