"""MuZero search through ``mctx.muzero_policy``, extended only through its hooks (SPEC §2).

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


def qtransform_tree_minmax(tree: mctx.Tree, node_index: chex.Numeric) -> chex.Array:
    """Q of ``node_index``'s children normalised by the min/max over *all* visited edges.

    muzero-general keeps one MinMaxStats per search, widened with the value of every edge seen in
    backup; here the bounds are the min/max of the current Q of every visited edge in the tree
    (the same set, with current rather than historical values). As in muzero-general, raw Q is used
    while max <= min, and unvisited children score 0. ``tree`` is unbatched. Returns ``[A]``.
    """
    visited = tree.children_visits > 0  # [N, A]
    all_q = tree.children_rewards + tree.children_discounts * tree.children_values
    q_max = jnp.max(jnp.where(visited, all_q, -jnp.inf))
    q_min = jnp.min(jnp.where(visited, all_q, jnp.inf))
    q = tree.qvalues(node_index)
    normalised = jnp.where(q_max > q_min, (q - q_min) / jnp.where(q_max > q_min, q_max - q_min, 1.0), q)
    return jnp.where(tree.children_visits[node_index] > 0, normalised, 0.0)


QTRANSFORMS: dict[str, Callable] = {
    "tree_minmax": qtransform_tree_minmax,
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
    random, and exact ties are broken uniformly (SPEC §2.2). mctx instead starts the root at one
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
    """
    recurrent_fn = make_recurrent_fn(net, discount, two_player)
    root_fn = make_root_fn(net)
    selection = dict(pb_c_init=pb_c_init, pb_c_base=pb_c_base, qtransform=QTRANSFORMS[qtransform])
    interior = functools.partial(mctx.muzero_action_selection, **selection)
    root_select = {
        "mctx": functools.partial(interior, depth=0),
        "muzero_general": functools.partial(muzero_general_root_selection, **selection),
    }[root_selection]

    def policy(params, key, root, invalid_actions):
        tree = mctx.search(
            params, key, root=root, recurrent_fn=recurrent_fn,
            root_action_selection_fn=root_select, interior_action_selection_fn=interior,
            num_simulations=num_simulations, invalid_actions=invalid_actions,
        )
        weights = visit_policy(tree)
        return mctx.PolicyOutput(action=jnp.argmax(weights, axis=-1).astype(jnp.int32),
                                 action_weights=weights, search_tree=tree)

    def search(params, key, obs, legal, noise):
        noise_key, search_key = jax.random.split(key)
        s0 = net.apply(params, obs, method="represent")
        root = root_fn(params, s0)
        noisy = add_root_noise(noise_key, root.prior_logits, legal, dirichlet_alpha,
                               dirichlet_fraction)
        root = root.replace(prior_logits=jnp.where(noise, noisy, root.prior_logits))
        # Root prior logits of illegal actions are already -1e9 when noise is on; mask always.
        root = root.replace(prior_logits=jnp.where(legal, root.prior_logits, _NEG))
        return policy(params, search_key, root, invalid_actions=~legal)

    return search


def root_value(tree: mctx.Tree) -> chex.Array:
    """muzero-general's root value: the mean backed-up return, *excluding* the root's own network
    value that mctx counts as the root's first visit (SPEC §2.10). ``[B]``."""
    root = mctx.Tree.ROOT_INDEX
    visits = tree.node_visits[:, root]
    total = tree.node_values[:, root] * visits - tree.raw_values[:, root]
    return jnp.where(visits > 1, total / jnp.maximum(visits - 1, 1), tree.raw_values[:, root])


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
