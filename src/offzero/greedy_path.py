"""Greedy paths through `mctx` search trees, as off-policy MuZero training targets.

Borges & Oliveira ("Combining Off and On-Policy Training in Model-Based RL") reuse the search
tree built at play time: from the root they follow the most-visited child until a node has no
visited child, giving a simulated trajectory a^1..a^N with node values v^0..v^N and visit
policies pi^0..pi^N. If N is below the unroll length K they search again from the leaf. The
rewards along the path (from a cloned env, or the model) and the node values give n-step value
targets z^k with a look-ahead that shrinks to 0 at the end of the path.

This module needs only jax, chex and mctx: copy it into any mctx project.

Shapes: B batch, A actions, L = `max_len` (path length cap), "..." the embedding's own shape.
Perspective: all values are mctx's, i.e. `node_values[k]` is the value of node s^k in the frame
the search backs up in; with the usual two-player convention (`recurrent_fn` returns discount
-1) that is the player to move at s^k, and `rewards[k]` is the reward to the player making move
k+1 (the player to move at s^k).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp
import mctx

__all__ = [
    "PAD_ACTION", "ExtendInfo", "GreedyPath", "extend_greedy_path", "greedy_path",
    "greedy_value_targets", "no_noise_muzero_policy", "visit_distribution",
]

PAD_ACTION = 0  # actions past the path's end: a valid index, so it is safe to embed or step.
RootFn = Callable[[Any, chex.PRNGKey, Any], mctx.RootFnOutput]
# An mctx policy function: (params, rng_key, root, recurrent_fn, num_simulations=...,
# invalid_actions=..., **kwargs) -> mctx.PolicyOutput, e.g. mctx.muzero_policy.
PolicyFn = Callable[..., mctx.PolicyOutput]


def visit_distribution(counts: chex.Array) -> chex.Array:
    """``counts [..., A]`` (visit counts of a node's children, any integer or float type) as the
    distribution counts / sum, uniform 1/A where the sum is 0 (a leaf, padding): a path's
    policy targets (the paper's pi^k, muzero-general's ``child_visits``), so that they can be
    stored as counts in one or two bytes and read back as the same distributions."""
    counts = counts.astype(jnp.float32)
    total = jnp.sum(counts, axis=-1, keepdims=True)
    return jnp.where(total > 0, counts / jnp.maximum(total, 1), 1.0 / counts.shape[-1])


@chex.dataclass(frozen=True)
class GreedyPath:
    """A greedy path per batch row, padded to fixed length (``mask`` says what is real).

    actions: ``[B, L]`` int32, a^{k+1} taken at node s^k; ``PAD_ACTION`` (0) past the end.
    node_indices: ``[B, L+1]`` int32, index of s^k in the tree passed to `greedy_path`;
      ``mctx.Tree.UNVISITED`` (-1) at padding and at nodes appended by `extend_greedy_path`.
    segments: ``[B, L+1]`` int32, which search supplied the statistics of s^k: 0 the original
      tree, r >= 1 the r-th extra search of `extend_greedy_path`; -1 at padding.
    node_values: ``[B, L+1]`` tree.node_values at s^k (search value; mctx counts the node's own
      network value as one visit); 0 at padding.
    raw_values: ``[B, L+1]`` tree.raw_values at s^k (the network's value); 0 at padding.
    visits: ``[B, L+1]`` int32 tree.node_visits at s^k; 0 at padding.
    rewards: ``[B, L]`` tree.children_rewards of edge s^k -> s^{k+1} (the model's predicted
      u^{k+1}); 0 past the end.
    discounts: ``[B, L]`` tree.children_discounts of that edge; 0 past the end.
    child_visits: ``[B, L+1, A]`` int32 tree.children_visits at s^k; 0 at padding.
    policies (a property): ``[B, L+1, A]`` :func:`visit_distribution` of ``child_visits``,
      children_visits / sum at s^k; uniform 1/A where s^k has no visited child (the leaf) and
      at padding.
    embeddings: ``[B, L+1, ...]`` tree.embeddings at s^k (a pytree like the tree's); 0 at padding.
    lengths: ``[B]`` int32, the number of actions N (0..L).
    mask: ``[B, L+1]`` bool, True for nodes s^0..s^N.
    """

    actions: chex.Array
    node_indices: chex.Array
    segments: chex.Array
    node_values: chex.Array
    raw_values: chex.Array
    visits: chex.Array
    rewards: chex.Array
    discounts: chex.Array
    child_visits: chex.Array
    embeddings: Any
    lengths: chex.Array
    mask: chex.Array

    @property
    def policies(self) -> chex.Array:
        return visit_distribution(self.child_visits)


class ExtendInfo(NamedTuple):
    """What `extend_greedy_path` did: ``[B]`` arrays, then scalars."""

    lengths_before: chex.Array  # [B] int32
    lengths_after: chex.Array  # [B] int32
    extended: chex.Array  # [B] bool, the row needed (and got) extra searches
    fraction_extended: chex.Array  # [] float32
    num_rounds: chex.Array  # [] int32, searches run (each over the whole batch)


def _masked(x: chex.Array, mask: chex.Array) -> chex.Array:
    """Zeros ``x [n, ...]`` where ``mask [n]`` is False."""
    mask = mask.reshape(mask.shape + (1,) * (x.ndim - 1))
    return jnp.where(mask, x, jnp.zeros_like(x))


def _greedy_path_one(tree: mctx.Tree, max_len: int, root_action: chex.Array) -> GreedyPath:
    """`greedy_path` for one unbatched tree (fields without the B axis); ``root_action < 0``:
    the most visited root child."""

    def step(carry, _):
        node, alive = carry
        child_visits = tree.children_visits[node]  # [A]
        action = jnp.argmax(child_visits).astype(jnp.int32)  # the first maximum wins ties
        at_root = (node == mctx.Tree.ROOT_INDEX) & (root_action >= 0)
        action = jnp.where(at_root, root_action, action).astype(jnp.int32)
        child = tree.children_index[node, action]
        moves = alive & (child_visits[action] > 0) & (child != mctx.Tree.UNVISITED)
        next_node = jnp.where(moves, child, node)
        out = (jnp.where(moves, action, PAD_ACTION), jnp.where(moves, child, mctx.Tree.UNVISITED))
        return (next_node, moves), (out, moves)

    root = jnp.asarray(mctx.Tree.ROOT_INDEX, jnp.int32)
    _, ((actions, children), moved) = jax.lax.scan(
        step, (root, jnp.asarray(True)), None, length=max_len)
    length = jnp.sum(moved).astype(jnp.int32)
    node_indices = jnp.concatenate([root[None], children]).astype(jnp.int32)
    mask = jnp.arange(max_len + 1) <= length
    nodes = jnp.where(mask, node_indices, 0)  # safe gather indices
    parents = nodes[:-1]

    return GreedyPath(
        actions=actions.astype(jnp.int32),
        node_indices=node_indices,
        segments=jnp.where(mask, 0, -1).astype(jnp.int32),
        node_values=_masked(tree.node_values[nodes], mask),
        raw_values=_masked(tree.raw_values[nodes], mask),
        visits=_masked(tree.node_visits[nodes], mask).astype(jnp.int32),
        rewards=_masked(tree.children_rewards[parents, actions], moved),
        discounts=_masked(tree.children_discounts[parents, actions], moved),
        child_visits=_masked(tree.children_visits[nodes], mask).astype(jnp.int32),
        embeddings=jax.tree.map(lambda e: _masked(e[nodes], mask), tree.embeddings),
        lengths=length,
        mask=mask,
    )


def greedy_path(tree: mctx.Tree, max_len: int,
                root_action: chex.Array | None = None) -> GreedyPath:
    """The greedy path of each tree in a batch (the paper, section 3.1).

    From the root, repeatedly move to the child with the most visits (ties: lowest action
    index), stopping at a node with no visited child or after ``max_len`` actions. So the leaf
    s^N has >= 1 visit and a real value. Pure and jit-able (``max_len`` is static).

    Args:
      tree: a batched `mctx.Tree`, e.g. ``mctx.muzero_policy(...).search_tree``.
      max_len: L, the most actions a path may hold; it sets every output shape.
      root_action: optional ``[B]`` first action of each path, to break ties among the most
        visited root children another way. ``mctx.gumbel_muzero_policy``'s ``action`` is always
        one of them (sequential halving's winner among the most visited, ties broken by
        gumbel + logits + Q), while with few simulations its root visits tie often (2
        simulations over 2 actions: always [1, 1]). None: the first most visited child.

    Returns:
      A `GreedyPath` with ``[B, L]`` edge and ``[B, L+1]`` node arrays (see its docstring).
    """
    batch = tree.node_visits.shape[0]
    if root_action is None:
        root_action = jnp.full((batch,), -1, jnp.int32)
    return jax.vmap(_greedy_path_one, in_axes=(0, None, 0))(tree, max_len, root_action)


def _splice_one(old: GreedyPath, new: GreedyPath, need: chex.Array,
                segment: chex.Array) -> GreedyPath:
    """Replaces ``old``'s leaf and appends ``new`` (rooted at that leaf) where ``need``."""
    max_len = old.actions.shape[0]
    start = old.lengths
    q = jnp.arange(max_len + 1) - start  # position in ``new`` of each output node
    take = need & (q >= 0) & (q <= new.lengths)
    qn = jnp.clip(q, 0, max_len)
    qe = q[:-1]  # the edge leaving output node p is new's edge p - start
    take_edge = need & (qe >= 0) & (qe < new.lengths)
    qe = jnp.clip(qe, 0, max_len - 1)

    def pick(o, n, t, idx):
        t = t.reshape(t.shape + (1,) * (o.ndim - 1))
        return jnp.where(t, n[idx], o)

    lengths = jnp.where(need, jnp.minimum(start + new.lengths, max_len), start)
    return GreedyPath(
        actions=pick(old.actions, new.actions, take_edge, qe),
        # The old leaf keeps its index in the original tree; appended nodes have none there.
        node_indices=jnp.where(take & (q > 0), mctx.Tree.UNVISITED, old.node_indices),
        segments=jnp.where(take, segment, old.segments).astype(jnp.int32),
        node_values=pick(old.node_values, new.node_values, take, qn),
        raw_values=pick(old.raw_values, new.raw_values, take, qn),
        visits=pick(old.visits, new.visits, take, qn),
        rewards=pick(old.rewards, new.rewards, take_edge, qe),
        discounts=pick(old.discounts, new.discounts, take_edge, qe),
        child_visits=pick(old.child_visits, new.child_visits, take, qn),
        embeddings=jax.tree.map(lambda o, n: pick(o, n, take, qn), old.embeddings,
                                new.embeddings),
        lengths=lengths,
        mask=jnp.arange(max_len + 1) <= lengths,
    )


def no_noise_muzero_policy(*args: Any, **kwargs: Any) -> mctx.PolicyOutput:
    """``mctx.muzero_policy`` without root noise unless asked for (``dirichlet_fraction=0``): the
    default search of `extend_greedy_path`, since a leaf is no place to explore."""
    return mctx.muzero_policy(*args, **{"dirichlet_fraction": 0.0, **kwargs})


def extend_greedy_path(
    path: GreedyPath,
    *,
    params: Any,
    rng_key: chex.PRNGKey,
    root_fn: RootFn,
    recurrent_fn: mctx.RecurrentFn,
    min_len: int,
    num_simulations: int,
    policy_fn: PolicyFn = no_noise_muzero_policy,
    follow_policy_action: bool = False,
    max_rounds: int | chex.Array | None = None,
    invalid_actions: chex.Array | Callable[[Any], chex.Array] | None = None,
    **policy_kwargs: Any,
) -> tuple[GreedyPath, ExtendInfo]:
    """Searches again from the leaf of every path shorter than K = ``min_len`` (the paper's
    "more simulations on the leaf node", section 3.1).

    Each round (a ``lax.while_loop``) runs one search of ``num_simulations`` over the whole
    batch from each path's leaf embedding and splices the new tree's greedy path onto the rows
    still shorter than K, truncating at L; it stops when no row is short, or after
    ``max_rounds`` (default K: a round adds >= 1 action). ``policy_fn`` is any mctx policy
    function, called as ``policy_fn(params, rng_key, root, recurrent_fn, num_simulations=...,
    invalid_actions=..., **policy_kwargs)``: ``mctx.muzero_policy`` (the default, without root
    noise), ``mctx.gumbel_muzero_policy``, or a ``functools.partial`` of either.

    Splice convention: the old leaf s^N is the new search's root and is not duplicated; its
    statistics are replaced by the new root's (mctx counts the root's network value as its
    first visit, so this is the old leaf's visit plus S more, as muzero-general's
    ``override_root_with=leaf``). It keeps its ``node_indices`` entry; appended nodes get
    ``mctx.Tree.UNVISITED`` and ``segments`` = the round (1, 2, ...) that supplied a node.

    Randomness: round r (from 0) uses ``root_key, search_key = jax.random.split(
    jax.random.fold_in(rng_key, r))`` for ``root_fn`` and ``policy_fn``.

    Args:
      path: ``[B, ...]`` greedy paths, e.g. from `greedy_path`; L is taken from it.
      params, rng_key: forwarded to ``root_fn``, ``recurrent_fn`` and ``policy_fn``.
      root_fn: ``root_fn(params, rng_key, embedding [B, ...]) -> mctx.RootFnOutput``: the
        prediction network at a leaf embedding.
      recurrent_fn: the search's ``mctx.RecurrentFn``.
      min_len: K, the minimum number of actions wanted (static, <= L).
      num_simulations: simulations per extra search (static).
      policy_fn: the mctx policy function that searches from each leaf (see above).
      follow_policy_action: start each new segment with the search's ``action`` (right for
        ``gumbel_muzero_policy``, whose action is a most visited child; ``muzero_policy``
        samples its action) instead of the first most visited child.
      max_rounds: most extra searches (an int or int array; may be traced); defaults to K.
      invalid_actions: ``[B, A]`` mask (1 = invalid) for every new root, or a function of the
        leaf embedding returning one; None: all actions valid, as at interior nodes.
      **policy_kwargs: passed to ``policy_fn`` (``qtransform``, ``pb_c_init``, ``max_depth``,
        ``gumbel_scale``, ...).

    Returns:
      ``(path, info)``: the extended `GreedyPath` (same shapes) and an `ExtendInfo`.
    """
    max_len = path.actions.shape[-1]
    if not 0 <= min_len <= max_len:
        raise ValueError(f"min_len={min_len} must be in [0, max_len={max_len}].")
    max_rounds = min_len if max_rounds is None else max_rounds
    search = functools.partial(
        policy_fn, num_simulations=num_simulations, **policy_kwargs)
    round_fn = functools.partial(
        _extension_round, params=params, rng_key=rng_key, root_fn=root_fn,
        recurrent_fn=recurrent_fn, search=search, min_len=min_len, invalid_actions=invalid_actions,
        follow_policy_action=follow_policy_action)

    def cond(state):
        r, p = state
        return (r < max_rounds) & jnp.any(p.lengths < min_len)

    num_rounds, extended = jax.lax.while_loop(cond, round_fn, (jnp.asarray(0, jnp.int32), path))
    was_short = path.lengths < min_len
    return extended, ExtendInfo(
        lengths_before=path.lengths,
        lengths_after=extended.lengths,
        extended=was_short,
        fraction_extended=jnp.mean(was_short.astype(jnp.float32)),
        num_rounds=num_rounds,
    )


def _extension_round(state, *, params, rng_key, root_fn, recurrent_fn, search, min_len,
                     invalid_actions, follow_policy_action):
    """Round r of `extend_greedy_path`: one search from every leaf, spliced where still short."""
    r, p = state
    max_len = p.actions.shape[-1]
    need = p.lengths < min_len
    root_key, search_key = jax.random.split(jax.random.fold_in(rng_key, r))
    batch_range = jnp.arange(p.lengths.shape[0])
    leaf = jax.tree.map(lambda e: e[batch_range, p.lengths], p.embeddings)
    mask = invalid_actions(leaf) if callable(invalid_actions) else invalid_actions
    out = search(params, search_key, root_fn(params, root_key, leaf), recurrent_fn,
                 invalid_actions=mask)
    segment = greedy_path(out.search_tree, max_len, out.action if follow_policy_action else None)
    p = jax.vmap(_splice_one, in_axes=(0, 0, 0, None))(p, segment, need, r + 1)
    return r + 1, p


def _value_targets_one(rewards: chex.Array, node_values: chex.Array, discounts: chex.Array,
                       length: chex.Array, td_steps: int) -> chex.Array:
    """z^k for one path: rewards/discounts ``[L]``, node_values ``[L+1]`` -> ``[L+1]``."""
    max_len = rewards.shape[0]
    k = jnp.arange(max_len + 1)
    n = jnp.clip(jnp.minimum(td_steps, length - k), 0)  # variable look-ahead n_k

    def add_term(i, carry):
        acc, scale = carry  # scale = prod_{j<i} d^{k+1+j}
        on = i < n
        idx = jnp.clip(k + i, 0, max_len - 1)
        acc = acc + jnp.where(on, scale * rewards[idx], 0.0)
        return acc, jnp.where(on, scale * discounts[idx], scale)

    zeros = jnp.zeros(max_len + 1, node_values.dtype)
    acc, scale = jax.lax.fori_loop(0, min(td_steps, max_len), add_term,
                                   (zeros, jnp.ones_like(zeros)))
    z = acc + scale * node_values[jnp.clip(k + n, 0, max_len)]
    return jnp.where(k <= length, z, 0.0)


def greedy_value_targets(
    rewards: chex.Array,
    node_values: chex.Array,
    lengths: chex.Array,
    *,
    td_steps: int,
    discount: chex.Numeric | chex.Array = 1.0,
    alternate_sign: bool = False,
) -> chex.Array:
    """n-step value targets along greedy paths, with the paper's shrinking look-ahead (section 3.1).

    z^k = sum_{i<n_k} d^i u^{k+1+i} + d^{n_k} v(s^{k+n_k}), n_k = min(td_steps, N - k), for
    k = 0..L; so z^N = v(s^N), and z^k = 0 for k > N. ``d`` is ``discount`` (gamma), negated
    when ``alternate_sign`` (two-player games, values from the mover's view, players
    alternating each move: reward term i keeps its sign for even i, the bootstrap gets
    (-1)^{n_k}). A per-step ``discount [B, L]`` multiplies along the path instead (e.g.
    ``path.discounts`` from an mctx model that already returns -1 for two players).

    Args:
      rewards: ``[B, L]`` u^1..u^L, u^{j} the reward of move j to its mover (a cloned env's
        rewards, or ``path.rewards``, the model's); entries past N are ignored.
      node_values: ``[B, L+1]`` v(s^0..s^L), e.g. ``path.node_values``.
      lengths: ``[B]`` N, e.g. ``path.lengths``.
      td_steps: the n-step horizon (static).
      discount: gamma, a scalar, or ``[B, L]`` per-step discounts.
      alternate_sign: flip the sign every move (two-player zero-sum).

    Returns:
      ``[B, L+1]`` value targets, 0 past each path's end.
    """
    chex.assert_rank([rewards, node_values, lengths], [2, 2, 1])
    batch, max_len = rewards.shape
    chex.assert_shape(node_values, (batch, max_len + 1))
    d = jnp.broadcast_to(jnp.asarray(discount, rewards.dtype), (batch, max_len))
    if alternate_sign:
        d = -d
    return jax.vmap(_value_targets_one, in_axes=(0, 0, 0, 0, None))(
        rewards, node_values, d, lengths, td_steps)
