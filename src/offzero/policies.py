"""Search policies: how self-play and the test games search, act and read the policy target.

A :class:`SearchPolicy` bundles one mctx search with the choices that go with it. The trainer
uses nothing else of the search, so a new policy is a new factory, not an edit of the core:

    def my_policy(cfg, net, two_player) -> SearchPolicy: ...
    trainer = make_train(cfg, policy=my_policy)

Two ship with offzero (``search=`` in the config):

* ``muzero``: MuZero's pUCT search (``mctx.search`` with ``mctx.muzero_action_selection`` and
  the hooks of :mod:`offzero.search`: Dirichlet noise over legal actions, muzero-general's Q
  normalisation and root selection). Self-play samples the root visit counts with the
  temperature schedule; test games take the most visited action; the policy target is the root
  visit distribution; greedy paths are extended with ``mctx.muzero_policy`` without noise.
* ``gumbel``: ``mctx.gumbel_muzero_policy`` (Danihelka et al., 2022). Self-play plays its
  ``action`` (sequential halving's winner; the Gumbel noise is the exploration, so the
  temperature schedule does not apply); test games play it with ``gumbel_scale = 0`` unless
  ``eval_noise``; the policy target is its improved policy ``action_weights``, as in the Gumbel
  MuZero paper; greedy paths start from its ``action`` (a most visited root child) and are
  extended with the same search without Gumbel noise.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax.numpy as jnp
import mctx

from offzero.config import Config
from offzero.networks import Network
from offzero.search import (
    QTRANSFORMS,
    make_recurrent_fn,
    make_root_fn,
    make_search,
    select_action,
)


class SearchPolicy(NamedTuple):
    """One search and how the trainer uses it (every function is per seed and vmappable).

    search: ``(params, key, obs [B, ...], legal [B, A], noise: bool) -> mctx.PolicyOutput``;
      ``action_weights`` is the on-policy policy target, ``search_tree`` the tree whose greedy
      path gives the off-policy targets. ``noise`` is static: self-play passes True, test games
      ``cfg.eval_noise``.
    act: ``(key, out, temperature) -> [B]`` int32, the self-play move.
    test_action: ``(out) -> [B]`` int32, the test games' move.
    path_root_action: ``(out) -> [B] | None``, the first action of the greedy path (None: the
      most visited root child, the paper's rule); see ``offzero.greedy_path.greedy_path``.
    extend: the mctx policy function that extends short greedy paths, its options bound
      (``offzero.greedy_path.extend_greedy_path``'s ``policy_fn``).
    follow_extension_action: ``extend_greedy_path``'s ``follow_policy_action``.
    """

    name: str
    search: Callable
    act: Callable
    test_action: Callable
    path_root_action: Callable
    extend: Callable
    follow_extension_action: bool


PolicyFactory = Callable[[Config, Network, bool], SearchPolicy]


def most_visited(out: mctx.PolicyOutput):
    """``[B]`` the first most visited root child of each tree."""
    visits = out.search_tree.children_visits[:, mctx.Tree.ROOT_INDEX]
    return jnp.argmax(visits, axis=-1).astype(jnp.int32)


def muzero_policy(cfg: Config, net: Network, two_player: bool) -> SearchPolicy:
    """MuZero's search as offzero has always run it (``search=muzero``)."""
    search = make_search(
        net, num_simulations=cfg.num_simulations, discount=cfg.discount, two_player=two_player,
        dirichlet_alpha=cfg.dirichlet_alpha, dirichlet_fraction=cfg.dirichlet_fraction,
        pb_c_init=cfg.pb_c_init, pb_c_base=cfg.pb_c_base, qtransform=cfg.qtransform,
        root_selection=cfg.root_selection,
    )

    def act(key, out, temperature):
        visits = out.search_tree.children_visits[:, mctx.Tree.ROOT_INDEX]
        return select_action(key, visits, temperature)

    extend = functools.partial(
        mctx.muzero_policy, qtransform=QTRANSFORMS[cfg.qtransform], pb_c_init=cfg.pb_c_init,
        pb_c_base=cfg.pb_c_base, dirichlet_fraction=0.0)
    return SearchPolicy("muzero", search, act, most_visited, lambda out: None, extend, False)


def gumbel_policy(cfg: Config, net: Network, two_player: bool) -> SearchPolicy:
    """Gumbel MuZero's search, ``mctx.gumbel_muzero_policy`` (``search=gumbel``)."""
    recurrent_fn = make_recurrent_fn(net, cfg.discount, two_player)
    root_fn = make_root_fn(net)
    options = dict(max_num_considered_actions=cfg.gumbel_considered_actions)

    def search(params, key, obs, legal, noise: bool):
        root = root_fn(params, net.apply(params, obs, method="represent"))
        return mctx.gumbel_muzero_policy(
            params, key, root, recurrent_fn, num_simulations=cfg.num_simulations,
            invalid_actions=~legal, gumbel_scale=cfg.gumbel_scale if noise else 0.0, **options)

    extend = functools.partial(mctx.gumbel_muzero_policy, gumbel_scale=0.0, **options)
    return SearchPolicy("gumbel", search, lambda key, out, temperature: out.action,
                        lambda out: out.action, lambda out: out.action, extend, True)


POLICIES: dict[str, PolicyFactory] = {"muzero": muzero_policy, "gumbel": gumbel_policy}


def make_policy(cfg: Config, net: Network, two_player: bool) -> SearchPolicy:
    """The search policy that ``cfg.search`` names."""
    return POLICIES[cfg.search](cfg, net, two_player)
