"""The profile section's operation count (experiments/bench_sections/profile.py): matmul FLOPs of
a jaxpr with every scan's trip count, the largest branch of a cond, a while loop's body once,
convolutions, and in-place updates left out of the other ops. Tracing only, nothing compiled."""

import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import pytest

sys.path.insert(0, str(Path(__file__).parents[1] / "experiments"))
from bench_sections.profile import NO_SOURCE, program_ops  # noqa: E402
from offzero.networks import normalize_hidden  # noqa: E402

A = jnp.ones((8, 16))
W = jnp.ones((16, 16))
DOT = 2 * 8 * 16 * 16


def test_a_matmul_counts_2mnk_and_a_scan_multiplies_its_body():
    assert program_ops(lambda x: x @ W, A)["matmul_flops"] == DOT
    scanned = lambda x: jax.lax.scan(lambda y, _: (y @ W, None), x, None, length=7)[0]
    assert program_ops(scanned, A)["matmul_flops"] == 7 * DOT
    nested = lambda x: jax.lax.scan(lambda y, _: (scanned(y), None), x, None, length=3)[0]
    assert program_ops(nested, A)["matmul_flops"] == 21 * DOT
    assert program_ops(jax.vmap(lambda x: x @ W), jnp.ones((5, 8, 16)))["matmul_flops"] == 5 * DOT


def test_a_cond_counts_its_largest_branch_and_a_while_loop_its_body_once():
    cond = lambda x: jax.lax.cond(x[0, 0] > 0, lambda y: (y @ W) @ W, lambda y: y, x)
    assert program_ops(cond, A)["matmul_flops"] == 2 * DOT
    loop = lambda x: jax.lax.while_loop(lambda c: c[0] < 5, lambda c: (c[0] + 1, c[1] @ W), (0, x))
    ops = program_ops(loop, A)
    assert ops["matmul_flops"] == DOT and ops["while_loops"] == 1


def test_a_convolution_counts_its_multiply_adds():
    x, k = jnp.ones((2, 3, 3, 4)), jnp.ones((3, 3, 4, 5))  # NHWC, HWIO, SAME: 2*3*3 outputs x 5
    conv = lambda x, k: jax.lax.conv_general_dilated(x, k, (1, 1), "SAME",
                                                     dimension_numbers=("NHWC", "HWIO", "NHWC"))
    assert program_ops(conv, x, k)["matmul_flops"] == pytest.approx(2 * (3 * 3 * 4) * (2 * 3 * 3 * 5))


def test_in_place_updates_are_not_counted_as_work():
    big = jnp.zeros((1000,))
    update = lambda b, u: jax.lax.dynamic_update_slice(b, u, (3,))
    assert program_ops(update, big, jnp.ones((2,)))["other_elements"] == 0
    assert program_ops(lambda b: jnp.tanh(b), big)["other_elements"] == 1000


def test_every_operation_is_credited_to_the_function_that_made_it():
    ops = program_ops(lambda x: normalize_hidden(x @ W) + 1.0, A)
    by = ops["by_source"]
    assert by["offzero/networks.py:normalize_hidden"]["other_elements"] >= 8 * 16  # min, max, ...
    assert by[NO_SOURCE]["matmul_flops"] == DOT  # made here, in no package of ours
    assert sum(v["other_elements"] for v in by.values()) == ops["other_elements"]
    assert sum(v["matmul_flops"] for v in by.values()) == ops["matmul_flops"]
