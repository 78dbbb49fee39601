import functools

import jax
import jax.numpy as jnp
import mctx
import numpy as np

from offzero.networks import MuZeroNet
from offzero.search import (
    QTRANSFORMS,
    add_root_noise,
    make_search,
    qtransform_tree_minmax,
    root_value,
    select_action,
    visit_policy,
)


def _tiny_search(two_player=False, qtransform="tree_minmax", sims=8, num_actions=3):
    net = MuZeroNet(num_actions=num_actions, encoding_size=4, support_size=5)
    params = net.init(jax.random.PRNGKey(0), jnp.zeros((1, 6)), jnp.zeros((1,), jnp.int32))
    search = make_search(net, num_simulations=sims, discount=0.9, two_player=two_player,
                         dirichlet_alpha=0.25, dirichlet_fraction=0.25, pb_c_init=1.25,
                         pb_c_base=19652.0, qtransform=qtransform)
    return params, search


def test_search_shapes_root_value_and_policy():
    params, search = _tiny_search()
    obs = jax.random.normal(jax.random.PRNGKey(1), (5, 6))
    legal = jnp.ones((5, 3), bool)
    out = jax.jit(search, static_argnums=4)(params, jax.random.PRNGKey(2), obs, legal, True)
    tree = out.search_tree
    root = mctx.Tree.ROOT_INDEX
    assert tree.node_visits.shape == (5, 9)
    np.testing.assert_array_equal(tree.node_visits[:, root], 9)
    pol = visit_policy(tree)
    np.testing.assert_allclose(pol.sum(-1), 1.0, rtol=1e-6)
    # muzero-general's root value: mean of the 8 backed-up returns, network value excluded.
    child_q = (tree.children_rewards[:, root]
               + tree.children_discounts[:, root] * tree.children_values[:, root])
    n = tree.children_visits[:, root]
    expected = jnp.sum(n * child_q, -1) / jnp.sum(n, -1)
    np.testing.assert_allclose(root_value(tree), expected, rtol=1e-4, atol=1e-5)


def test_invalid_root_actions_never_visited_and_two_player_discount():
    params, search = _tiny_search(two_player=True, qtransform="parent_siblings")
    obs = jax.random.normal(jax.random.PRNGKey(3), (4, 6))
    legal = jnp.array([[True, False, True]] * 4)
    out = search(params, jax.random.PRNGKey(4), obs, legal, True)
    assert int(out.search_tree.children_visits[:, 0, 1].max()) == 0
    np.testing.assert_allclose(out.search_tree.children_discounts[:, 0, 0], -0.9)


def test_root_noise_only_on_legal_actions():
    logits = jnp.zeros((1000, 3))
    legal = jnp.broadcast_to(jnp.array([True, False, True]), (1000, 3))
    noisy = add_root_noise(jax.random.PRNGKey(0), logits, legal, 0.3, 0.25)
    probs = jax.nn.softmax(noisy, -1)
    assert float(probs[:, 1].max()) < 1e-6
    np.testing.assert_allclose(probs.sum(-1), 1.0, rtol=1e-5)
    np.testing.assert_allclose(probs[:, 0].mean(), 0.5, atol=0.02)
    assert float(probs[:, 0].std()) > 0.05  # the noise is really there
    np.testing.assert_array_equal(add_root_noise(jax.random.PRNGKey(0), logits, legal, 0.3, 0.0)
                                  [:, 0], jnp.log(0.5 * jnp.ones(1000)))


def test_select_action_temperature():
    counts = jnp.array([[3, 5, 5, 0]] * 4000)
    greedy = select_action(jax.random.PRNGKey(0), counts, 0.0)
    np.testing.assert_array_equal(greedy, 1)  # first maximum
    sampled = select_action(jax.random.PRNGKey(1), counts, 1.0)
    freq = np.bincount(np.asarray(sampled), minlength=4) / 4000
    np.testing.assert_allclose(freq, [3 / 13, 5 / 13, 5 / 13, 0], atol=0.03)
    sharp = select_action(jax.random.PRNGKey(2), counts, 0.25)
    freq = np.bincount(np.asarray(sharp), minlength=4) / 4000
    w = np.array([3, 5, 5, 0]) ** 4.0
    np.testing.assert_allclose(freq, w / w.sum(), atol=0.03)


def _hand_tree(children_visits, children_values, children_rewards):
    """Unbatched tree of 3 nodes, 2 actions, with only the fields the qtransform reads."""
    n, a = children_visits.shape
    z = jnp.zeros((n, a))
    return mctx.Tree(
        node_visits=jnp.zeros(n, jnp.int32), raw_values=jnp.zeros(n), node_values=jnp.zeros(n),
        parents=jnp.zeros(n, jnp.int32), action_from_parent=jnp.zeros(n, jnp.int32),
        children_index=jnp.zeros((n, a), jnp.int32), children_prior_logits=z,
        children_visits=jnp.asarray(children_visits), children_rewards=jnp.asarray(children_rewards),
        children_discounts=jnp.ones((n, a)), children_values=jnp.asarray(children_values),
        embeddings=jnp.zeros((n, 1)), root_invalid_actions=jnp.zeros(a), extra_data=None,
    )


def test_tree_minmax_qtransform_uses_whole_tree():
    visits = jnp.array([[2, 1], [1, 0], [0, 0]])
    values = jnp.array([[1.0, 3.0], [5.0, 9.0], [0.0, 0.0]])
    rewards = jnp.array([[0.0, 0.0], [-1.0, 0.0], [0.0, 0.0]])
    tree = _hand_tree(visits, values, rewards)
    edges = functools.partial(qtransform_tree_minmax, include_root=False)
    # visited edges: Q = 1, 3 (root) and 4 (node 1, action 0); node 1 action 1 is unvisited.
    np.testing.assert_allclose(edges(tree, 0), [0.0, 2 / 3], rtol=1e-6)
    np.testing.assert_allclose(edges(tree, 1), [1.0, 0.0], rtol=1e-6)
    # a single visited edge: max == min, raw Q is used (muzero-general's MinMaxStats rule)
    one = _hand_tree(jnp.array([[1, 0], [0, 0], [0, 0]]), values, rewards)
    np.testing.assert_allclose(edges(one, 0), [1.0, 0.0])


def test_tree_minmax_bounds_include_the_root_as_muzero_general():
    """muzero-general also widens the bounds with the root's 0 + discount * value(), where
    value() is the mean return of the simulations (mctx's first root visit, the network value,
    taken out)."""
    visits = jnp.array([[2, 1], [1, 0], [0, 0]])
    values = jnp.array([[1.0, 3.0], [5.0, 9.0], [0.0, 0.0]])
    rewards = jnp.array([[0.0, 0.0], [-1.0, 0.0], [0.0, 0.0]])
    # root: 1 + 3 visits in mctx's count, raw (network) value 2, mean 1 over the 4 visits, so
    # the 3 simulations returned 1 * 4 - 2 = 2 in all: value() = 2 / 3; discount 0.5 below.
    tree = _hand_tree(visits, values, rewards).replace(
        node_visits=jnp.array([4, 1, 0]), node_values=jnp.array([1.0, 0.0, 0.0]),
        raw_values=jnp.array([2.0, 0.0, 0.0]), children_discounts=jnp.full((3, 2), 0.5))
    # edges: Q = 0.5, 1.5 (root), 1.5 (node 1, action 0); the root entry 0.5 * 2/3 = 1/3 is the min
    np.testing.assert_allclose(qtransform_tree_minmax(tree, 0), [1 / 7, 1.0], rtol=1e-6)
    # the config names: tree_minmax_root is this; tree_minmax keeps the edge-only bounds
    np.testing.assert_allclose(QTRANSFORMS["tree_minmax_root"](tree, 0), [1 / 7, 1.0], rtol=1e-6)
    np.testing.assert_allclose(QTRANSFORMS["tree_minmax"](tree, 0), [0.0, 1.0], rtol=1e-6)
    # one visited edge (Q = 2 + 0.5 * 1 = 2.5) and the root entry 0.5 * 1: max > min already, so
    # the edge scores 1 where the bounds without the root give its raw 2.5
    one = _hand_tree(jnp.array([[1, 0], [0, 0], [0, 0]]), values, rewards).replace(
        node_visits=jnp.array([2, 0, 0]), node_values=jnp.array([1.5, 0.0, 0.0]),
        raw_values=jnp.array([2.0, 0.0, 0.0]), children_discounts=jnp.full((3, 2), 0.5),
        children_rewards=jnp.array([[2.0, 0.0], [0.0, 0.0], [0.0, 0.0]]))
    np.testing.assert_allclose(qtransform_tree_minmax(one, 0), [1.0, 0.0], rtol=1e-6)
    np.testing.assert_allclose(qtransform_tree_minmax(one, 0, include_root=False), [2.5, 0.0])
    # an unvisited root: no root entry, raw Q where max <= min (nothing visited here: all 0)
    empty = _hand_tree(jnp.zeros((3, 2), jnp.int32), values, rewards)
    np.testing.assert_allclose(qtransform_tree_minmax(empty, 0), [0.0, 0.0])


def test_muzero_general_root_selection_first_visit_uniform_then_puct():
    from offzero.search import muzero_general_root_selection

    n, a = 3, 3
    z = jnp.zeros((n, a))
    tree = mctx.Tree(
        node_visits=jnp.array([1, 0, 0]), raw_values=jnp.zeros(n), node_values=jnp.zeros(n),
        parents=jnp.zeros(n, jnp.int32), action_from_parent=jnp.zeros(n, jnp.int32),
        children_index=jnp.full((n, a), -1, jnp.int32),
        children_prior_logits=jnp.log(jnp.array([[0.8, 0.1, 0.1]] * n)),
        children_visits=jnp.zeros((n, a), jnp.int32), children_rewards=z,
        children_discounts=jnp.ones((n, a)), children_values=z, embeddings=jnp.zeros((n, 1)),
        root_invalid_actions=jnp.array([0.0, 0.0, 1.0]), extra_data=None,
    )
    select = jax.jit(jax.vmap(lambda k: muzero_general_root_selection(
        k, tree, 0, pb_c_init=1.25, pb_c_base=19652.0,
        qtransform=mctx.qtransform_by_parent_and_siblings)))
    first = np.asarray(select(jax.random.split(jax.random.PRNGKey(0), 2000)))
    # N_parent = 0: every score is 0, so the choice is uniform over the two legal actions
    freq = np.bincount(first, minlength=3) / 2000
    np.testing.assert_allclose(freq, [0.5, 0.5, 0.0], atol=0.04)
    # after one visit of action 1 (Q = 0): pUCT = sqrt(1) * pb_c * prior / (1 + n)
    visited = tree.replace(children_visits=jnp.zeros((n, a), jnp.int32).at[0, 1].set(1))
    again = jax.vmap(lambda k: muzero_general_root_selection(
        k, visited, 0, pb_c_init=1.25, pb_c_base=19652.0,
        qtransform=mctx.qtransform_by_parent_and_siblings))(jax.random.split(jax.random.PRNGKey(1), 10))
    np.testing.assert_array_equal(again, 0)  # 0.8 * pb_c > 0.1 * pb_c / 2 + q-score


def test_vmapped_seeds_search_as_one_batch_and_each_gets_its_own_tree():
    """Under vmap over seeds the search runs as one flat mctx batch (custom_vmap); every seed's
    tree equals the tree it gets alone, with noise on and off and both root selections."""
    net = MuZeroNet(num_actions=3, encoding_size=4, support_size=5)
    seeds, roots = 3, 4
    params = jax.vmap(lambda k: net.init(k, jnp.zeros((1, 6)), jnp.zeros((1,), jnp.int32)))(
        jax.random.split(jax.random.PRNGKey(0), seeds))
    obs = jax.random.normal(jax.random.PRNGKey(1), (seeds, roots, 6))
    legal = jax.random.bernoulli(jax.random.PRNGKey(3), 0.7, (seeds, roots, 3)).at[..., 0].set(True)
    keys = jax.random.split(jax.random.PRNGKey(2), seeds)
    for root_selection in ("mctx", "muzero_general"):
        search = make_search(net, num_simulations=12, discount=-0.9, two_player=True,
                             dirichlet_alpha=0.25, dirichlet_fraction=0.25, pb_c_init=1.25,
                             pb_c_base=19652.0, qtransform="tree_minmax",
                             root_selection=root_selection)
        for noise in (True, False):
            run = lambda p, k, o, m, noise=noise, search=search: search(p, k, o, m, noise)
            both = jax.jit(jax.vmap(run))(params, keys, obs, legal).search_tree
            assert both.children_visits.shape == (seeds, roots, 13, 3)
            # the batched rule really ran: mctx's arrays are [S * B, nodes], not [S, B, nodes]
            jaxpr = str(jax.make_jaxpr(jax.vmap(run))(params, keys, obs, legal))
            assert f"[{seeds * roots},13]" in jaxpr
            for i in range(seeds):
                alone = jax.jit(run)(jax.tree.map(lambda x, i=i: x[i], params), keys[i], obs[i],
                                     legal[i]).search_tree
                np.testing.assert_array_equal(alone.children_visits, both.children_visits[i])
                np.testing.assert_allclose(alone.node_values, both.node_values[i], rtol=1e-5,
                                           atol=1e-6)
            # different seeds search differently (their own parameters and keys)
            assert not np.array_equal(both.children_visits[0], both.children_visits[1])
