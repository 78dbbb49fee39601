"""Known-answer tests for offzero.greedy_path: hand-built trees, a real search, targets."""

import chex
import jax
import jax.numpy as jnp
import mctx
import numpy as np
import pytest

from offzero.greedy_path import (
    PAD_ACTION,
    extend_greedy_path,
    greedy_path,
    greedy_value_targets,
)

UNV = mctx.Tree.UNVISITED
jit_greedy_path = jax.jit(greedy_path, static_argnums=1)  # one compile per shape, shared


def make_tree(children_index, children_visits, node_values=None, embeddings=None) -> mctx.Tree:
    """A batched mctx.Tree from small ``[B, N, A]`` arrays; other fields derived or distinct.

    Rewards are 10 * node + action and discounts 0.5 + action / 10 so that gathers from the
    wrong edge show; raw values are node_values - 1.
    """
    ci = np.asarray(children_index, np.int32)
    cv = np.asarray(children_visits, np.int32)
    b, n, a = ci.shape
    node = np.arange(n)[None, :, None]
    act = np.arange(a)[None, None, :]
    values = (np.asarray(node_values, np.float32) if node_values is not None
              else np.tile(np.arange(n, dtype=np.float32) / 10, (b, 1)))
    if embeddings is None:
        embeddings = (np.arange(b)[:, None, None] * 100 + np.arange(n)[None, :, None]
                      * np.array([1.0, -1.0])).astype(np.float32)
    parents = np.full((b, n), -1, np.int32)
    from_parent = np.full((b, n), -1, np.int32)
    for bi, pi, ai in zip(*np.nonzero(ci >= 0), strict=True):
        parents[bi, ci[bi, pi, ai]] = pi
        from_parent[bi, ci[bi, pi, ai]] = ai
    node_visits = cv.sum(-1) + 1
    return mctx.Tree(
        node_visits=jnp.asarray(node_visits, jnp.int32),
        raw_values=jnp.asarray(values - 1),
        node_values=jnp.asarray(values),
        parents=jnp.asarray(parents),
        action_from_parent=jnp.asarray(from_parent),
        children_index=jnp.asarray(ci),
        children_prior_logits=jnp.zeros((b, n, a)),
        children_visits=jnp.asarray(cv),
        children_rewards=jnp.asarray(np.broadcast_to(10.0 * node + act, (b, n, a)), jnp.float32),
        children_discounts=jnp.asarray(np.broadcast_to(0.5 + act / 10, (b, n, a)), jnp.float32),
        # A higher value on a less-visited edge must not attract the greedy walk.
        children_values=jnp.asarray(np.broadcast_to(-act * 100.0, (b, n, a)), jnp.float32),
        embeddings=jax.tree.map(jnp.asarray, embeddings),
        root_invalid_actions=jnp.zeros((b, a)),
        extra_data=None,
    )


def three_trees() -> mctx.Tree:
    """Row 0: tie at the root then an early stop (N=2). Row 1: a chain of 5 (hits max_len=3).
    Row 2: a root with no visited child (N=0)."""
    n, a = 6, 3
    ci = np.full((3, n, a), UNV)
    cv = np.zeros((3, n, a))
    # Row 0: root children a0->1 (2 visits), a1->2 (2 visits, tie), a2->3 (1 visit).
    ci[0, 0] = [1, 2, 3]
    cv[0, 0] = [2, 2, 1]
    ci[0, 1, 1], cv[0, 1, 1] = 4, 1  # node 1 -> a1 -> node 4 (leaf: no visited child)
    ci[0, 2, 0], cv[0, 2, 0] = 5, 1  # the tied, higher-index branch goes deeper: not taken
    # Row 1: 0 -a2-> 1 -a0-> 2 -a1-> 3 -a2-> 4 -a0-> 5, plus a lesser branch at the root.
    for parent, (action, child) in enumerate([(2, 1), (0, 2), (1, 3), (2, 4), (0, 5)]):
        ci[1, parent, action] = child
        cv[1, parent, action] = 5 - parent
    return make_tree(ci, cv)


def test_hand_built_trees_known_answers():
    tree = three_trees()
    path = jit_greedy_path(tree, 3)
    np.testing.assert_array_equal(path.lengths, [2, 3, 0])
    np.testing.assert_array_equal(
        path.actions, [[0, 1, PAD_ACTION], [2, 0, 1], [PAD_ACTION] * 3])
    np.testing.assert_array_equal(
        path.node_indices, [[0, 1, 4, UNV], [0, 1, 2, 3], [0, UNV, UNV, UNV]])
    np.testing.assert_array_equal(path.segments, [[0, 0, 0, -1], [0, 0, 0, 0], [0, -1, -1, -1]])
    np.testing.assert_array_equal(
        path.mask, [[1, 1, 1, 0], [1, 1, 1, 1], [1, 0, 0, 0]])
    np.testing.assert_allclose(path.node_values, [[0, .1, .4, 0], [0, .1, .2, .3], [0, 0, 0, 0]])
    np.testing.assert_allclose(path.raw_values, [[-1, -.9, -.6, 0], [-1, -.9, -.8, -.7],
                                                 [-1, 0, 0, 0]], rtol=1e-6)
    np.testing.assert_array_equal(path.visits, [[6, 2, 1, 0], [6, 5, 4, 3], [1, 0, 0, 0]])
    # Edge k's reward is 10 * parent + action, its discount 0.5 + action / 10.
    np.testing.assert_allclose(path.rewards, [[0, 11, 0], [2, 10, 21], [0, 0, 0]])
    np.testing.assert_allclose(path.discounts, [[.5, .6, 0], [.7, .5, .6], [0, 0, 0]], rtol=1e-6)
    third = np.full(3, 1 / 3)
    np.testing.assert_allclose(path.policies[0], [[.4, .4, .2], [0, 1, 0], third, third])
    np.testing.assert_allclose(path.policies[1], [[0, 0, 1], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    np.testing.assert_allclose(path.policies[2], [third] * 4)
    np.testing.assert_allclose(path.embeddings[0], [[0, 0], [1, -1], [4, -4], [0, 0]])
    np.testing.assert_allclose(path.embeddings[1], [[100, 100], [101, 99], [102, 98],
                                                    [103, 97]])
    np.testing.assert_allclose(path.embeddings[2], [[200, 200], [0, 0], [0, 0], [0, 0]])


def test_long_max_len_and_shapes():
    path = jit_greedy_path(three_trees(), 7)
    np.testing.assert_array_equal(path.lengths, [2, 5, 0])
    np.testing.assert_array_equal(path.node_indices[1], [0, 1, 2, 3, 4, 5, UNV, UNV])
    chex.assert_shape([path.actions, path.rewards, path.discounts], (3, 7))
    chex.assert_shape([path.node_indices, path.node_values, path.mask], (3, 8))
    chex.assert_shape(path.policies, (3, 8, 3))
    chex.assert_shape(path.embeddings, (3, 8, 2))
    assert path.actions.dtype == jnp.int32 and path.lengths.dtype == jnp.int32


def test_compiles_once():
    tree = three_trees()

    @jax.jit
    @chex.assert_max_traces(n=1)
    def f(t):
        return greedy_path(t, 4)

    f(tree)
    f(tree.replace(node_values=tree.node_values + 1.0))


# A toy deterministic chain: the embedding is an integer position; action 1 moves right for
# reward 1, the others stay for reward 0; values are 0, so action 1 is best everywhere.
NUM_ACTIONS = 3


def toy_recurrent_fn(params, rng_key, action, embedding):
    del rng_key
    pos = embedding["pos"] + (action == 1).astype(jnp.int32)
    out = mctx.RecurrentFnOutput(
        reward=(action == 1).astype(jnp.float32),
        discount=jnp.full(action.shape, params["gamma"]),
        prior_logits=jnp.broadcast_to(params["logits"], action.shape + (NUM_ACTIONS,)),
        value=jnp.zeros(action.shape))
    return out, {"pos": pos, "feat": jnp.stack([pos, -pos], -1).astype(jnp.float32)}


def toy_root_fn(params, rng_key, embedding):
    del rng_key
    batch = embedding["pos"].shape[0]
    return mctx.RootFnOutput(
        prior_logits=jnp.broadcast_to(params["logits"], (batch, NUM_ACTIONS)),
        value=jnp.zeros((batch,)), embedding=embedding)


PARAMS = {"gamma": jnp.float32(0.9), "logits": jnp.zeros(NUM_ACTIONS)}


def start(pos):
    pos = jnp.asarray(pos, jnp.int32)
    return {"pos": pos, "feat": jnp.stack([pos, -pos], -1).astype(jnp.float32)}


def reference_walk(tree: mctx.Tree, max_len: int):
    """Slow numpy greedy walk: list of (actions, nodes) per batch row."""
    cv, ci = np.asarray(tree.children_visits), np.asarray(tree.children_index)
    walks = []
    for b in range(cv.shape[0]):
        node, actions, nodes = 0, [], [0]
        while len(actions) < max_len and cv[b, node].max() > 0:
            a = int(np.argmax(cv[b, node]))
            node = int(ci[b, node, a])
            actions.append(a)
            nodes.append(node)
        walks.append((actions, nodes))
    return walks


@pytest.mark.parametrize("max_len", [6, 20])  # every path hits the cap / none does
def test_real_search_matches_reference_walk(max_len):
    root = toy_root_fn(PARAMS, None, start([0, 3, 7, 1]))
    out = jax.jit(mctx.muzero_policy, static_argnums=(3, 4))(
        PARAMS, jax.random.PRNGKey(0), root, toy_recurrent_fn, 48, dirichlet_fraction=0.0)
    tree = out.search_tree
    path = jax.device_get(jit_greedy_path(tree, max_len))
    tree, out, root = jax.device_get((tree, out, root))
    for b, (actions, nodes) in enumerate(reference_walk(tree, max_len)):
        n = len(actions)
        assert int(path.lengths[b]) == n and (n == max_len) == (max_len == 6)
        np.testing.assert_array_equal(path.actions[b, :n], actions)
        np.testing.assert_array_equal(path.node_indices[b, :n + 1], nodes)
        np.testing.assert_allclose(path.node_values[b, :n + 1], tree.node_values[b, nodes])
        np.testing.assert_array_equal(path.visits[b, :n + 1], tree.node_visits[b, nodes])
        np.testing.assert_array_equal(path.embeddings["pos"][b, :n + 1],
                                      tree.embeddings["pos"][b, nodes])
        # The best action leads the way, and each step moves one position right.
        assert actions[:4] == [1, 1, 1, 1]
        np.testing.assert_array_equal(path.embeddings["pos"][b, :5],
                                      int(root.embedding["pos"][b]) + np.arange(5))
        np.testing.assert_allclose(path.rewards[b, :4], 1.0)
        np.testing.assert_allclose(path.policies[b, 0], out.action_weights[b], rtol=1e-6)
        leaf_policy = np.asarray(path.policies[b, n])
        if n < max_len:  # the leaf has no visited child: uniform
            np.testing.assert_allclose(leaf_policy, np.full(NUM_ACTIONS, 1 / 3))
        else:  # cut at the cap: the leaf's own visit distribution
            counts = np.asarray(tree.children_visits[b, nodes[-1]])
            np.testing.assert_allclose(leaf_policy, counts / counts.sum(), rtol=1e-6)


def _path_from_chain(lengths, max_len):
    """Hand-built trees over the toy model's embeddings: row b is a chain of lengths[b]
    action-1 steps, so the leaf embedding is pos = lengths[b]."""
    n = max(lengths) + 1
    ci = np.full((len(lengths), n, NUM_ACTIONS), UNV)
    cv = np.zeros_like(ci)
    for b, length in enumerate(lengths):
        for node in range(length):
            ci[b, node, 1] = node + 1
            cv[b, node, 1] = length - node
    pos = np.tile(np.arange(n, dtype=np.int32), (len(lengths), 1))
    tree = make_tree(ci, cv, embeddings={"pos": pos, "feat": np.stack([pos, -pos], -1)
                                         .astype(np.float32)})
    return jit_greedy_path(tree, max_len)


def _extend(path, key, **kw):
    return extend_greedy_path(path, params=PARAMS, rng_key=key, root_fn=toy_root_fn,
                              recurrent_fn=toy_recurrent_fn, **kw)


def test_extend_short_rows_only_and_matches_separate_search():
    max_len, k, sims = 6, 3, 6
    path = _path_from_chain([1, 4, 0], max_len)
    key = jax.random.PRNGKey(3)

    @jax.jit
    @chex.assert_max_traces(n=1)
    def fn(p, key):
        return _extend(p, key, min_len=k, num_simulations=sims, max_rounds=1)

    fn(path.replace(node_values=path.node_values + 1.0), jax.random.PRNGKey(4))
    ext, info = fn(path, key)  # the second call must reuse the first compile
    chex.assert_trees_all_equal_shapes_and_dtypes(ext, path)
    np.testing.assert_array_equal(info.lengths_before, [1, 4, 0])
    np.testing.assert_array_equal(info.extended, [True, False, True])
    assert int(info.num_rounds) == 1 and float(info.fraction_extended) == pytest.approx(2 / 3)
    # The long row is untouched.
    jax.tree.map(lambda a, b: np.testing.assert_array_equal(a[1], b[1]), ext, path)

    # Round 0's search, run by hand from the leaves with the documented keys.
    @jax.jit
    def by_hand(path, key):
        root_key, search_key = jax.random.split(jax.random.fold_in(key, 0))
        leaf = jax.tree.map(lambda e: e[jnp.arange(3), path.lengths], path.embeddings)
        out = mctx.muzero_policy(PARAMS, search_key, toy_root_fn(PARAMS, root_key, leaf),
                                 toy_recurrent_fn, num_simulations=sims, dirichlet_fraction=0.0)
        return greedy_path(out.search_tree, max_len)

    seg = jax.device_get(by_hand(path, key))
    ext, path = jax.device_get((ext, path))
    for b in (0, 2):
        n0, n1 = int(path.lengths[b]), int(seg.lengths[b])
        n = min(n0 + n1, max_len)
        assert int(ext.lengths[b]) == n >= k
        np.testing.assert_array_equal(ext.actions[b, :n0], path.actions[b, :n0])
        np.testing.assert_array_equal(ext.actions[b, n0:n], seg.actions[b, :n - n0])
        np.testing.assert_allclose(ext.rewards[b, n0:n], seg.rewards[b, :n - n0])
        # The old leaf takes the new root's statistics; appended nodes follow, not duplicated.
        np.testing.assert_allclose(ext.node_values[b, n0:n + 1], seg.node_values[b, :n - n0 + 1])
        np.testing.assert_allclose(ext.policies[b, n0:n + 1], seg.policies[b, :n - n0 + 1])
        np.testing.assert_array_equal(ext.visits[b, n0], sims + 1)
        # The toy model's position counts action-1 moves: embeddings follow the actions.
        moves = np.cumsum(np.asarray(ext.actions[b, :n]) == 1)
        np.testing.assert_array_equal(ext.embeddings["pos"][b, :n + 1], np.r_[0, moves])
        np.testing.assert_array_equal(ext.node_indices[b, :n0 + 1], path.node_indices[b, :n0 + 1])
        np.testing.assert_array_equal(ext.node_indices[b, n0 + 1:], UNV)
        np.testing.assert_array_equal(ext.segments[b, :n0], 0)
        np.testing.assert_array_equal(ext.segments[b, n0:n + 1], 1)
        np.testing.assert_array_equal(ext.segments[b, n + 1:], -1)
        np.testing.assert_array_equal(ext.mask[b], np.arange(max_len + 1) <= n)
        np.testing.assert_allclose(ext.policies[b, n + 1:], 1 / 3)


def test_extend_one_node_per_round_until_k():
    # One simulation per search adds exactly one action (the prior prefers action 1).
    params = {**PARAMS, "logits": jnp.array([0.0, 2.0, 0.0])}
    path = _path_from_chain([0, 1, 5], 5)
    kw = dict(params=params, rng_key=jax.random.PRNGKey(0), root_fn=toy_root_fn,
              recurrent_fn=toy_recurrent_fn, num_simulations=1, min_len=4)
    # max_rounds may be traced: both calls share one compile.
    extend = jax.jit(lambda p, rounds: extend_greedy_path(p, max_rounds=rounds, **kw))
    ext, info = extend(path, 4)
    np.testing.assert_array_equal(ext.lengths, [4, 4, 5])
    assert int(info.num_rounds) == 4
    np.testing.assert_array_equal(ext.actions, [[1, 1, 1, 1, 0]] * 2 + [[1] * 5])
    np.testing.assert_array_equal(ext.segments[0], [1, 2, 3, 4, 4, -1])
    np.testing.assert_array_equal(ext.segments[1], [0, 1, 2, 3, 3, -1])
    capped, info = extend(path, 2)
    np.testing.assert_array_equal(capped.lengths, [2, 3, 5])
    assert int(info.num_rounds) == 2
    with pytest.raises(ValueError):
        extend_greedy_path(path, **{**kw, "min_len": 6})


def test_value_targets_one_player_shrinking_lookahead():
    g = 0.5
    u = jnp.array([[1.0, 2.0, 3.0, 4.0, 99.0]])  # u^1..u^5; the path has N = 4
    v = jnp.array([[10.0, 20.0, 30.0, 40.0, 50.0, 99.0]])
    z = greedy_value_targets(u, v, jnp.array([4]), td_steps=2, discount=g)
    want = [1 + g * 2 + g**2 * 30,  # k=0: n=2
            2 + g * 3 + g**2 * 40,  # k=1: n=2
            3 + g * 4 + g**2 * 50,  # k=2: n=2 reaches the leaf
            4 + g * 50,  # k=3: n=1
            50,  # k=4 = N: n=0
            0]  # past N
    np.testing.assert_allclose(z[0], want, rtol=1e-6)


def test_value_targets_two_player_signs_and_batch():
    u = jnp.array([[1.0, 2.0, 4.0], [5.0, 0.0, 0.0]])
    v = jnp.array([[10.0, 20.0, 30.0, 40.0], [7.0, 8.0, 0.0, 0.0]])
    z = greedy_value_targets(u, v, jnp.array([3, 1]), td_steps=5, discount=1.0,
                             alternate_sign=True)
    np.testing.assert_allclose(z[0], [1 - 2 + 4 - 40, 2 - 4 + 40, 4 - 40, 40])
    np.testing.assert_allclose(z[1], [5 - 8, 8, 0, 0])
    # Per-step discounts of -1 (mctx's two-player convention) give the same targets.
    z2 = greedy_value_targets(u, v, jnp.array([3, 1]), td_steps=5, discount=-jnp.ones((2, 3)))
    np.testing.assert_allclose(z2, z)
    # td_steps = 1 alternates the bootstrap sign only once.
    z1 = greedy_value_targets(u, v, jnp.array([3, 1]), td_steps=1, alternate_sign=True)
    np.testing.assert_allclose(z1[0], [1 - 20, 2 - 30, 4 - 40, 40])


def test_value_targets_from_path_fields():
    path = jit_greedy_path(three_trees(), 3)
    z = jax.jit(greedy_value_targets, static_argnames="td_steps")(
        path.rewards, path.node_values, path.lengths, td_steps=3, discount=path.discounts)
    # Row 0: N=2, rewards (0, 11), discounts (.5, .6), values (0, .1, .4).
    np.testing.assert_allclose(z[0], [0 + .5 * 11 + .5 * .6 * .4, 11 + .6 * .4, .4, 0],
                               rtol=1e-6)
    np.testing.assert_allclose(z[2], [0, 0, 0, 0])
