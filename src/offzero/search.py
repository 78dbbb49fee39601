"""MuZero search through ``mctx.muzero_policy``, extended only through its hooks
(docs/decisions.md, "Search through mctx's hooks").

* the root comes from representation + prediction (``RootFnOutput``), with muzero-general's
  Dirichlet noise drawn over the *legal* root actions only (mctx's own noise is switched off),
* ``recurrent_fn`` is dynamics + prediction; two-player games use ``discount = -gamma`` so that
  every node value is from the view of the player to move there,
* ``qtransform_tree_minmax`` is muzero-general's tree-wide min-max normalisation of Q, offered
  beside mctx's ``qtransform_by_parent_and_siblings``,
* actions come from the root visit counts with a temperature (0 = argmax, first maximum).
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import chex
import jax
import jax.numpy as jnp
import mctx

from offzero.networks import Network
from offzero.support import support_to_scalar

_NEG = -1e9  # finite "minus infinity" for masked logits


def _simulation_mean(node_value: chex.Array, node_visits: chex.Array, raw_value: chex.Array):
    """muzero-general's ``value()`` of an mctx node: the mean backed-up return of its simulations,
    without the network value mctx counts as the node's first visit; that value while unvisited."""
    total = node_value * node_visits - raw_value
    return jnp.where(node_visits > 1, total / jnp.maximum(node_visits - 1, 1), raw_value)


def qtransform_tree_minmax(
    tree: mctx.Tree, node_index: chex.Numeric, *, include_root: bool = True
) -> chex.Array:
    """Q of ``node_index``'s children normalised by the min/max of the values in the whole tree.

    muzero-general keeps one MinMaxStats per search and widens it, during each backup, with
    ``reward + discount * value()`` of every node on the path, *the root included* (reward 0, its
    value the mean return of the simulations, without its own network value). Here the
    bounds are the current Q of every visited edge plus that root entry (``include_root``): the
    same set, with current rather than historical values. The root entry matters most early: with
    one visited edge and no root entry, max == min and the raw Q (up to 10 on MiniGrid, against a
    prior term of ~1) would decide the next simulation. As in muzero-general, raw Q is used while
    max <= min, and unvisited children score 0. ``tree`` is unbatched. Returns ``[A]``.
    """
    visited = tree.children_visits > 0  # [N, A]
    all_q = tree.children_rewards + tree.children_discounts * tree.children_values
    q_max = jnp.max(jnp.where(visited, all_q, -jnp.inf))
    q_min = jnp.min(jnp.where(visited, all_q, jnp.inf))
    if include_root:
        root = mctx.Tree.ROOT_INDEX
        visits = tree.node_visits[root]
        discount = tree.children_discounts[root, jnp.argmax(tree.children_visits[root])]
        entry = discount * _simulation_mean(tree.node_values[root], visits, tree.raw_values[root])
        q_max = jnp.where(visits > 1, jnp.maximum(q_max, entry), q_max)
        q_min = jnp.where(visits > 1, jnp.minimum(q_min, entry), q_min)
    q = tree.qvalues(node_index)
    normalised = jnp.where(q_max > q_min, (q - q_min) / jnp.where(q_max > q_min, q_max - q_min, 1.0), q)
    return jnp.where(tree.children_visits[node_index] > 0, normalised, 0.0)


QTRANSFORMS: dict[str, Callable] = {
    # the bounds over the visited edges only: the first form offered, kept so that runs made
    # with it re-run unchanged (docs/decisions.md, "Q normalisation")
    "tree_minmax": functools.partial(qtransform_tree_minmax, include_root=False),
    # with muzero-general's root entry too (its backpropagate updates MinMaxStats with the root)
    "tree_minmax_root": qtransform_tree_minmax,
    "parent_siblings": mctx.qtransform_by_parent_and_siblings,
}


def add_root_noise(
    key: chex.PRNGKey, prior_logits: chex.Array, legal: chex.Array, alpha: float, fraction: float
) -> chex.Array:
    """Mixes Dirichlet(alpha) noise over the legal actions into the prior. ``[B, A]`` logits."""
    probs = jax.nn.softmax(jnp.where(legal, prior_logits, _NEG), axis=-1)
    g = jnp.where(legal, jax.random.gamma(key, alpha, prior_logits.shape), 0.0)
    noise = g / jnp.maximum(jnp.sum(g, axis=-1, keepdims=True), 1e-30)
    mixed = (1.0 - fraction) * probs + fraction * noise
    return jnp.where(legal, jnp.log(jnp.maximum(mixed, 1e-30)), _NEG)


def muzero_general_root_selection(
    rng_key: chex.PRNGKey,
    tree: mctx.Tree,
    node_index: chex.Numeric,
    *,
    pb_c_init: float,
    pb_c_base: float,
    qtransform: Callable,
) -> chex.Array:
    """pUCT at the root as muzero-general computes it (a ``root_action_selection_fn`` hook).

    muzero-general's root visit count is the sum of its children's visits: the root's own network
    value is not a visit. So the first simulation scores every child 0 and picks one uniformly at
    random, and exact ties are broken uniformly (its ``select_child``). mctx instead starts the root at one
    visit, which sends the first simulation to the highest prior. ``tree`` is unbatched.
    """
    visits = tree.children_visits[node_index]
    n_parent = jnp.sum(visits).astype(jnp.float32)
    pb_c = pb_c_init + jnp.log((n_parent + pb_c_base + 1.0) / pb_c_base)
    prior = jax.nn.softmax(tree.children_prior_logits[node_index])
    score = jnp.sqrt(n_parent) * pb_c * prior / (visits + 1.0) + qtransform(tree, node_index)
    score = jnp.where(tree.root_invalid_actions > 0, -jnp.inf, score)
    ties = score >= jnp.max(score)
    return jax.random.categorical(rng_key, jnp.where(ties, 0.0, -jnp.inf)).astype(jnp.int32)


def make_recurrent_fn(net: Network, discount: float, two_player: bool) -> mctx.RecurrentFn:
    """Dynamics + prediction as an mctx ``recurrent_fn(params, rng, action [B], s [B, E])``."""
    step_discount = -discount if two_player else discount

    def recurrent_fn(params, rng, action, embedding):
        del rng
        s_next, reward_logits, _ = net.apply(params, embedding, action, method="dynamics")
        policy_logits, value_logits = net.apply(params, s_next, method="predict")
        out = mctx.RecurrentFnOutput(
            reward=support_to_scalar(reward_logits, net.support_size),
            discount=jnp.full(action.shape, step_discount, jnp.float32),
            prior_logits=policy_logits,
            value=support_to_scalar(value_logits, net.support_size),
        )
        return out, s_next

    return recurrent_fn


def make_root_fn(net: Network) -> Callable:
    """``root_fn(params, embedding [B, E]) -> mctx.RootFnOutput``: prediction at a hidden state."""

    def root_fn(params, embedding):
        policy_logits, value_logits = net.apply(params, embedding, method="predict")
        return mctx.RootFnOutput(
            prior_logits=policy_logits,
            value=support_to_scalar(value_logits, net.support_size),
            embedding=embedding,
        )

    return root_fn


def keyed_selection(selection_fn: Callable, *, root: bool) -> Callable:
    """Wraps an mctx action-selection hook so that its random tie-breaking is drawn from the
    root's own key (``tree.extra_data``, one ``[2]`` uint32 key per root) folded with the
    simulation count and the depth, instead of from mctx's key for the whole batch.

    A root's search then depends only on its own key, not on which other roots share the batch,
    which is what lets :func:`make_search` flatten the seeds into one batch and still give every
    seed the numbers it gets alone."""
    root_index = mctx.Tree.ROOT_INDEX

    def key_at(tree: mctx.Tree, depth) -> chex.PRNGKey:
        sim = tree.node_visits[root_index]  # 1 + simulations done: new for every simulation
        return jax.random.fold_in(jax.random.fold_in(tree.extra_data, sim), depth)

    if root:
        return lambda rng_key, tree, node_index: selection_fn(key_at(tree, 0), tree, node_index)
    return lambda rng_key, tree, node_index, depth: selection_fn(
        key_at(tree, depth), tree, node_index, depth)


def make_search(
    net: Network,
    *,
    num_simulations: int,
    discount: float,
    two_player: bool,
    dirichlet_alpha: float,
    dirichlet_fraction: float,
    pb_c_init: float,
    pb_c_base: float,
    qtransform: str,
    root_selection: str = "mctx",
) -> Callable:
    """Returns ``search(params, key, obs [B, ...], legal [B, A], noise: bool) -> PolicyOutput``.

    ``root_selection``: "mctx" (``mctx.muzero_policy`` as it is) or "muzero_general" (the same
    search through ``mctx.search`` with :func:`muzero_general_root_selection` at the root).

    **Seeds in one batch.** ``search`` is written for one seed, but under ``jax.vmap`` over seeds
    (with ``noise`` a Python bool) it runs *one* mctx search over the ``S * B`` roots of all seeds,
    each seed's network applied to its own roots inside ``recurrent_fn``
    (``jax.custom_batching.custom_vmap``). mctx's loops are already batched over roots; vmapping
    them again over seeds was 1.6x slower than one flat batch of the same roots (TicTacToe,
    5 seeds x 4 roots, one core: 7.3 against 4.7 ms per search). Tie-breaking uses per-root keys
    (:func:`keyed_selection`), so a seed's search is the same alone or in a batch.
    """
    recurrent_fn = make_recurrent_fn(net, discount, two_player)
    selection = dict(pb_c_init=pb_c_init, pb_c_base=pb_c_base, qtransform=QTRANSFORMS[qtransform])
    interior = functools.partial(mctx.muzero_action_selection, **selection)
    root_select = {
        "mctx": functools.partial(interior, depth=0),
        "muzero_general": functools.partial(muzero_general_root_selection, **selection),
    }[root_selection]
    seeds_search = _seeds_search(
        net, recurrent_fn, num_simulations=num_simulations,
        root_select=keyed_selection(root_select, root=True),
        interior=keyed_selection(interior, root=False),
        noise_options=dict(alpha=dirichlet_alpha, fraction=dirichlet_fraction))
    searches = {True: _one_seed(seeds_search, True), False: _one_seed(seeds_search, False)}

    def search(params, key, obs, legal, noise: bool):
        return searches[bool(noise)](params, key, obs, legal)  # noise is static (a Python bool)

    return search


def _seeds_search(net: Network, recurrent_fn: mctx.RecurrentFn, *, num_simulations: int,
                  root_select: Callable, interior: Callable, noise_options: dict) -> Callable:
    """``seeds_search(params, key, obs, legal, noise)``: the search of ``S`` seeds as one mctx
    batch of ``S * B`` roots; every argument has a leading ``[S]`` axis."""
    root_fn = make_root_fn(net)

    def seeds_recurrent_fn(params, rng, action, embedding):
        """``recurrent_fn`` over ``S * B`` roots with ``[S]`` stacked parameters."""
        seeds = jax.tree.leaves(params)[0].shape[0]
        split = lambda x: x.reshape(seeds, -1, *x.shape[1:])
        out, emb = jax.vmap(recurrent_fn, in_axes=(0, None, 0, 0))(
            params, rng, split(action), split(embedding))
        merge = lambda x: x.reshape(-1, *x.shape[2:])
        return jax.tree.map(merge, out), merge(emb)

    def seeds_search(params, key, obs, legal, noise: bool):
        seeds, batch = obs.shape[0], obs.shape[1]
        keys = jax.vmap(lambda k: jax.random.split(k, 3))(key)  # noise, mctx, roots
        s0 = jax.vmap(lambda p, o: net.apply(p, o, method="represent"))(params, obs)
        root = jax.vmap(root_fn)(params, s0)
        if noise:
            noisy = jax.vmap(lambda k, logits, ok: add_root_noise(k, logits, ok, **noise_options))(
                keys[:, 0], root.prior_logits, legal)
            root = root.replace(prior_logits=noisy)
        # Root prior logits of illegal actions are already -1e9 when noise is on; mask always.
        root = root.replace(prior_logits=jnp.where(legal, root.prior_logits, _NEG))
        root_keys = jax.vmap(lambda k: jax.random.split(k, batch))(keys[:, 2])
        merge = lambda x: x.reshape(seeds * batch, *x.shape[2:])
        tree = mctx.search(
            params, keys[0, 1], root=jax.tree.map(merge, root), recurrent_fn=seeds_recurrent_fn,
            root_action_selection_fn=root_select, interior_action_selection_fn=interior,
            num_simulations=num_simulations, invalid_actions=merge(~legal),
            extra_data=merge(root_keys),
        )
        tree = jax.tree.map(lambda x: x.reshape(seeds, batch, *x.shape[1:]), tree)
        weights = jax.vmap(visit_policy)(tree)
        return mctx.PolicyOutput(action=jnp.argmax(weights, axis=-1).astype(jnp.int32),
                                 action_weights=weights, search_tree=tree)

    return seeds_search


def _one_seed(seeds_search: Callable, noise: bool) -> Callable:
    """The search of one seed, which under ``jax.vmap`` over seeds becomes one call of
    ``seeds_search`` over all of them (``jax.custom_batching.custom_vmap``)."""

    @jax.custom_batching.custom_vmap
    def one(params, key, obs, legal):
        add = lambda x: x[None]
        out = seeds_search(jax.tree.map(add, params), add(key), add(obs), add(legal), noise)
        return jax.tree.map(lambda x: x[0], out)

    @one.def_vmap
    def _seeds(axis_size, in_batched, params, key, obs, legal):
        args = (params, key, obs, legal)
        args = jax.tree.map(
            lambda x, b: x if b else jnp.broadcast_to(x, (axis_size, *jnp.shape(x))),
            args, tuple(in_batched))
        out = seeds_search(*args, noise)
        return out, jax.tree.map(lambda _: True, out)

    return one


def root_value(tree: mctx.Tree) -> chex.Array:
    """muzero-general's root value: the mean backed-up return, *excluding* the root's own network
    value that mctx counts as the root's first visit (docs/decisions.md, "Root value"). ``[B]``."""
    root = mctx.Tree.ROOT_INDEX
    return _simulation_mean(tree.node_values[:, root], tree.node_visits[:, root],
                            tree.raw_values[:, root])


def visit_policy(tree: mctx.Tree) -> chex.Array:
    """Root child-visit distribution ``[B, A]`` (the on-policy policy target)."""
    visits = tree.children_visits[:, mctx.Tree.ROOT_INDEX].astype(jnp.float32)
    return visits / jnp.maximum(jnp.sum(visits, axis=-1, keepdims=True), 1.0)


def select_action(key: chex.PRNGKey, visit_counts: chex.Array, temperature: chex.Numeric):
    """Samples ``a ~ N(a)^(1/T)`` per row; ``T = 0`` takes the first most-visited action. ``[B]``."""
    counts = visit_counts.astype(jnp.float32)
    greedy = jnp.argmax(counts, axis=-1)
    logits = jnp.where(counts > 0, jnp.log(jnp.maximum(counts, 1e-30)), -jnp.inf)
    sampled = jax.random.categorical(key, logits / jnp.maximum(temperature, 1e-6), axis=-1)
    return jnp.where(temperature > 0, sampled, greedy).astype(jnp.int32)
