"""Greedy-path targets from an mctx search, on a toy model (needs only jax, mctx, greedy_path).

A corridor of cells 0..5 with an absorbing goal at 5: actions left / stay / right, reward 1 for
the step that enters the goal, gamma = 0.9. The "model" is exact; its value head is a rough
guess, 0.8 * gamma^(distance - 1), so the search has something to improve on. Run:

    python experiments/mctx_greedy_path_example.py
"""

import jax
import jax.numpy as jnp
import mctx
import numpy as np

from offzero.greedy_path import extend_greedy_path, greedy_path, greedy_value_targets

GOAL, NUM_ACTIONS, GAMMA = 5, 3, 0.9
MAX_LEN, MIN_LEN, TD_STEPS = 8, 5, 3  # L, K, n


def value_head(cell):
    return jnp.where(cell == GOAL, 0.0, 0.8 * GAMMA ** (GOAL - cell - 1.0))


def recurrent_fn(params, rng_key, action, cell):
    """Model step: (cell, action) -> reward, discount, prior, value; next cell."""
    del params, rng_key
    next_cell = jnp.where(cell == GOAL, GOAL, jnp.clip(cell + action - 1, 0, GOAL))
    out = mctx.RecurrentFnOutput(
        reward=((next_cell == GOAL) & (cell != GOAL)).astype(jnp.float32),
        discount=jnp.full(cell.shape, GAMMA),
        prior_logits=jnp.zeros(cell.shape + (NUM_ACTIONS,)),
        value=value_head(next_cell))
    return out, next_cell


def root_fn(params, rng_key, cell):
    """Prediction at an embedding (here the cell itself): uniform prior, the value head."""
    del params, rng_key
    return mctx.RootFnOutput(prior_logits=jnp.zeros(cell.shape + (NUM_ACTIONS,)),
                             value=value_head(cell), embedding=cell)


@jax.jit
def targets(rng_key, cells):
    """Search at ``cells [B]``, take and extend the greedy path, build value targets."""
    search_key, extend_key = jax.random.split(rng_key)
    out = mctx.muzero_policy(None, search_key, root_fn(None, None, cells), recurrent_fn,
                             num_simulations=24, dirichlet_fraction=0.0)
    path = greedy_path(out.search_tree, MAX_LEN)
    extended, info = extend_greedy_path(
        path, params=None, rng_key=extend_key, root_fn=root_fn, recurrent_fn=recurrent_fn,
        min_len=MIN_LEN, num_simulations=8)
    # Here the model's rewards stand in for a cloned env's (they are exact in this toy).
    z = greedy_value_targets(extended.rewards, extended.node_values, extended.lengths,
                             td_steps=TD_STEPS, discount=GAMMA)
    return path, extended, info, z


def show(name, path, z, b):
    n = int(path.lengths[b])
    print(f"  {name}: N = {n}")
    print("     k  cell  a^k+1  u^k+1  v(s^k)  visits  round  pi^k (left, stay, right)   z^k")
    for k in range(n + 1):
        act = f"{int(path.actions[b, k]):5d}  {float(path.rewards[b, k]):5.2f}" if k < n \
            else "    -      -"
        pi = np.array2string(np.asarray(path.policies[b, k]), precision=2, floatmode="fixed")
        zk = f"{float(z[b, k]):6.3f}" if z is not None else "     -"
        print(f"    {k:2d}  {int(path.embeddings[b, k]):4d}  {act}  {float(path.node_values[b, k]):6.3f}"
              f"  {int(path.visits[b, k]):6d}  {int(path.segments[b, k]):5d}  {pi:24s}  {zk}")


def main():
    cells = jnp.array([0, 3], jnp.int32)
    path, extended, info, z = jax.device_get(targets(jax.random.PRNGKey(0), cells))
    print(f"greedy paths, L = {MAX_LEN}, K = {MIN_LEN}, n = {TD_STEPS}, gamma = {GAMMA}")
    print(f"extension: lengths {info.lengths_before} -> {info.lengths_after}, "
          f"rounds run {int(info.num_rounds)}, fraction extended {float(info.fraction_extended)}")
    for b, cell in enumerate(np.asarray(cells)):
        print(f"\nrow {b}: start in cell {cell} (goal {GOAL})")
        show("play-time tree", path, None, b)
        show("after extend_greedy_path, with value targets", extended, z, b)


if __name__ == "__main__":
    main()
