"""Known-answer tests for offzero.offpolicy (Algorithm 2): clone rollouts and simulated targets
(docs/decisions.md, "The off-policy targets").

Every expected number below is worked out by hand in the comments. Paths are hand-built
``GreedyPath`` values (one unbatched path, as ``offpolicy_targets`` takes them) that follow the
``greedy_path`` conventions: zero values at padding, no child visits (uniform policies) at the
leaf and padding, ``PAD_ACTION`` past the end.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from offzero import envs
from offzero.greedy_path import PAD_ACTION, GreedyPath
from offzero.offpolicy import (
    OffPolicyTargets,
    clone_rollout,
)
from offzero.offpolicy import offpolicy_targets as eager_offpolicy_targets

# Jitted (compiled once per env and configuration: faster than op-by-op on a busy CPU); the
# vmap/jit test below compares it with the eager function.
offpolicy_targets = jax.jit(eager_offpolicy_targets, static_argnums=0, static_argnames=(
    "num_unroll_steps", "td_steps", "discount", "two_player", "bootstrap", "past_end"))
clone_rollout = jax.jit(clone_rollout, static_argnums=0, static_argnames="ignore_done")

D, R = 0, 1  # MiniGrid actions: Down, Right
# One env object each, shared by the tests.
MINIGRID, CARTPOLE, TICTACTOE = envs.make("minigrid", n=3), envs.make("cartpole"), envs.make("tictactoe")


def make_path(actions, length, node_values, raw_values=None, policies=None, num_actions=2,
              two_player=False) -> GreedyPath:
    """An unbatched GreedyPath with ``L = len(actions)``; ``node_values`` etc. are ``[L+1]``.

    ``policies`` gives the rows of the real non-leaf nodes 0..length-1, as the child visits of
    ``SIMS`` simulations; the leaf and the padding get no visits (uniform), as ``greedy_path``
    makes them. Values past ``length`` must be 0.
    """
    actions = np.asarray(actions, np.int32)
    L = actions.shape[0]
    nodes = np.arange(L + 1)
    mask = nodes <= length
    edge = np.arange(L) < length
    node_values = np.asarray(node_values, np.float32)
    raw = node_values - 0.25 if raw_values is None else np.asarray(raw_values, np.float32)
    visits = np.zeros((L + 1, num_actions), np.int32)
    if policies is not None:
        visits[:length] = as_visits(policies)
    assert node_values.shape == raw.shape == (L + 1,)
    return GreedyPath(
        actions=jnp.asarray(np.where(edge, actions, PAD_ACTION), jnp.int32),
        node_indices=jnp.asarray(np.where(mask, nodes, -1), jnp.int32),
        segments=jnp.asarray(np.where(mask, 0, -1), jnp.int32),
        node_values=jnp.asarray(np.where(mask, node_values, 0.0), jnp.float32),
        raw_values=jnp.asarray(np.where(mask, raw, 0.0), jnp.float32),
        visits=jnp.asarray(np.where(mask, L + 1 - nodes, 0), jnp.int32),
        rewards=jnp.zeros((L,), jnp.float32),  # the model's rewards: unused by offpolicy_targets
        discounts=jnp.asarray(np.where(edge, -1.0 if two_player else 1.0, 0.0), jnp.float32),
        child_visits=jnp.asarray(visits),
        embeddings=jnp.asarray(np.where(mask[:, None], np.stack([nodes, -nodes], 1), 0),
                               jnp.float32),
        lengths=jnp.asarray(length, jnp.int32),
        mask=jnp.asarray(mask),
    )


SIMS = 180  # a number of simulations that turns every policy of these tests into whole visits


def as_visits(policies):
    """Policy rows as the child visits of ``SIMS`` simulations (they must be whole)."""
    visits = np.asarray(policies, np.float64) * SIMS
    np.testing.assert_allclose(visits, np.rint(visits), atol=1e-3)
    return np.rint(visits).astype(np.int32)


def two_way(p):
    """Policy rows [p, 1 - p] for two-action envs."""
    return [[q, 1.0 - q] for q in p]


def assert_targets(t: OffPolicyTargets, *, value, reward, policy, mask, actions=None):
    np.testing.assert_allclose(t.value, value, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(t.reward, reward, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(t.policy, policy, rtol=1e-6)
    np.testing.assert_array_equal(t.mask, mask)
    if actions is not None:
        for k, a in enumerate(actions):
            if a is not None:
                assert int(t.actions[k]) == a, (k, t.actions)


def over_keys(env, state, path, n, **kw) -> OffPolicyTargets:
    """Targets for keys PRNGKey(0..n-1) in one vmapped call (leading axis n)."""
    keys = jax.vmap(jax.random.PRNGKey)(jnp.arange(n))
    return jax.jit(jax.vmap(lambda k: eager_offpolicy_targets(env, state, path, k, **kw)))(keys)


def snapshot(state):
    return jax.tree.map(np.array, state)


def assert_same_state(a, b):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


# ---------------------------------------------------------------------------------------------
# 1. MiniGrid n=3: a greedy path that reaches the goal at its 4th action, with 2 more after it.

GAMMA_MG = 0.978
# Down, Down, Right, Right: (0,0) -> (1,0) -> (2,0) -> (2,1) -> (2,2) = goal (reward 10, done).
# The two extra Rights after the goal hit the absorbing state.
MG_ACTIONS = [D, D, R, R, R, R]
MG_VALUES = [0.5, 1.5, 2.5, 3.5, 4.5, 5.5, 6.5]  # nonzero at and past the terminal node 4
MG_RAW = [0.05, 0.15, 0.25, 0.35, 0.45, 0.55, 0.65]
MG_P = [0.8, 0.7, 0.6, 0.9, 0.3, 0.4]  # node 4 (terminal) has a non-uniform path policy


def minigrid_case():
    env = MINIGRID
    state = env.reset(jax.random.PRNGKey(0))
    path = make_path(MG_ACTIONS, 6, MG_VALUES, MG_RAW, two_way(MG_P))
    return env, state, path


def test_minigrid_clone_rollout():
    env, state, path = minigrid_case()
    rewards, done = clone_rollout(env, state, path.actions)
    # u = [0, 0, 0, 10, 0, 0]: the goal at step 4, absorbing (reward 0) afterwards.
    np.testing.assert_allclose(rewards, [0, 0, 0, 10, 0, 0])
    np.testing.assert_array_equal(done, [0, 0, 0, 1, 1, 1])


def test_minigrid_goal_cuts_path_k3():
    env, state, path = minigrid_case()
    t = offpolicy_targets(env, state, path, jax.random.PRNGKey(1), num_unroll_steps=3,
                          td_steps=7, discount=GAMMA_MG, two_player=False)
    # N = 6 but the clone ends after action 4, so N' = 4; n_k = min(7, 4 - k) = 4, 3, 2, 1.
    # The bootstrap node is always s^4 (terminal, value 0):
    #   z^0 = 0 + g*0 + g^2*0 + g^3*10 + g^4*0 = 10 * 0.978^3 = 10 * 0.935441352 = 9.35441352
    #   z^1 = 10 * g^2 = 10 * 0.956484 = 9.56484
    #   z^2 = 10 * g   = 9.78
    #   z^3 = 10       (u^4) + g * 0
    assert_targets(
        t, value=[9.35441352, 9.56484, 9.78, 10.0],
        reward=[0, 0, 0, 0],  # entry 0 unused, then u^1..u^3 = 0, 0, 0
        policy=two_way(MG_P[:4]),  # nodes 0..3 are live: the path's own policies
        mask=[1, 1, 1, 1],
        actions=[0, D, D, R],
    )


def test_minigrid_goal_terminal_node_k5():
    env, state, path = minigrid_case()
    kw = dict(num_unroll_steps=5, td_steps=7, discount=GAMMA_MG, two_player=False)
    t = offpolicy_targets(env, state, path, jax.random.PRNGKey(1), **kw)
    # As above, plus z^4 = v(s^4) = 0 (terminal node, although node_values[4] = 4.5), and
    # z^5 = 0 (past N' = 4, although the path is real there and node_values[5] = 5.5).
    uniform = [0.5, 0.5]
    assert_targets(
        t, value=[9.35441352, 9.56484, 9.78, 10.0, 0.0, 0.0],
        reward=[0, 0, 0, 0, 10, 0],  # u^4 = 10 (the goal), u^5 = 0 (cut)
        policy=two_way(MG_P[:4]) + [uniform, uniform],  # uniform at and after the terminal
        mask=[1, 1, 1, 1, 1, 0],
        actions=[0, D, D, R, R, None],  # a^4 (the goal move) is greedy; a^5 is random
    )
    # a^5 = R on the path; past N' the action is random, so some key must give Down.
    last = over_keys(env, state, path, 16, **kw).actions[:, 5]
    assert set(np.asarray(last).tolist()) == {D, R}


def test_minigrid_clone_ignoring_done_pays_the_goal_again():
    """``past_end="continue"`` (Algorithm 2 as printed): the copy is stepped past the goal, where
    both moves are wall no-ops, so each later step pays 10 again and nothing is cut."""
    env, state, path = minigrid_case()
    rewards, done = clone_rollout(env, state, path.actions, ignore_done=True)
    np.testing.assert_allclose(rewards, [0, 0, 0, 10, 10, 10])
    np.testing.assert_array_equal(done, [0, 0, 0, 0, 0, 0])
    t = offpolicy_targets(env, state, path, jax.random.PRNGKey(1), num_unroll_steps=5,
                          td_steps=7, discount=GAMMA_MG, two_player=False, past_end="continue")
    # N' = N = 6, n_k = 6 - k, bootstrap from v(s^6) = 6.5 for every k:
    # z^k = sum_{i < 6-k} g^i u^{k+1+i} + g^(6-k) * 6.5 with u = [0, 0, 0, 10, 10, 10].
    g, u = GAMMA_MG, [0, 0, 0, 10, 10, 10]
    z = [sum(g**i * u[k + i] for i in range(6 - k)) + g ** (6 - k) * 6.5 for k in range(6)]
    assert_targets(
        t, value=z, reward=[0, 0, 0, 0, 10, 10], policy=two_way(MG_P), mask=[1] * 6,
        actions=[0, D, D, R, R, R],
    )
    # The default (absorb) cuts the same path at the goal: different targets.
    absorbed = offpolicy_targets(env, state, path, jax.random.PRNGKey(1), num_unroll_steps=5,
                                 td_steps=7, discount=GAMMA_MG, two_player=False)
    assert not np.allclose(absorbed.value, t.value)


def test_minigrid_tree_and_network_bootstrap():
    env, state, path = minigrid_case()
    kw = dict(num_unroll_steps=5, td_steps=2, discount=GAMMA_MG, two_player=False)
    t = offpolicy_targets(env, state, path, jax.random.PRNGKey(1), **kw)
    # td = 2: n_k = min(2, 4 - k) = 2, 2, 2, 1, 0, -.
    #   z^0 = u1 + g u2 + g^2 v(s^2) = 0.956484 * 2.5 = 2.39121
    #   z^1 = u2 + g u3 + g^2 v(s^3) = 0.956484 * 3.5 = 3.347694
    #   z^2 = u3 + g u4 + g^2 v(s^4) = 0.978 * 10 + 0 (s^4 terminal) = 9.78
    #   z^3 = u4 + g v(s^4) = 10;  z^4 = v(s^4) = 0;  z^5 = 0
    np.testing.assert_allclose(t.value, [2.39121, 3.347694, 9.78, 10.0, 0.0, 0.0], rtol=1e-5)
    t = offpolicy_targets(env, state, path, jax.random.PRNGKey(1), bootstrap="network", **kw)
    # Same with raw_values: z^0 = 0.956484 * 0.25 = 0.239121, z^1 = 0.956484 * 0.35 = 0.3347694.
    np.testing.assert_allclose(t.value, [0.239121, 0.3347694, 9.78, 10.0, 0.0, 0.0], rtol=1e-5)


# ---------------------------------------------------------------------------------------------
# 2. A path shorter than K (N = 1) whose end is not terminal (Cartpole: reward 1 per step).

GAMMA_CP = 0.997


def short_cartpole_case(garbage_padding=False):
    env = CARTPOLE
    state = env.state_from(jnp.zeros((4,)))
    # L = 3, N = 1: a^1 = 1 (push right); nodes s^0, s^1 real; s^1 is the leaf.
    path = make_path([1, 0, 0], 1, [0.4, 2.0, 0.0, 0.0], [0.3, 1.5, 0.0, 0.0], [[0.25, 0.75]])
    if garbage_padding:  # padding content must not leak into the targets
        path = path.replace(
            actions=jnp.array([1, 1, 1], jnp.int32),
            node_values=jnp.array([0.4, 2.0, 7.0, 8.0]),
            raw_values=jnp.array([0.3, 1.5, 7.0, 8.0]),
            child_visits=jnp.asarray(as_visits([[0.25, 0.75], [0.5, 0.5], [0.9, 0.1], [0.2, 0.8]])),
        )
    return env, state, path


@pytest.mark.parametrize("garbage_padding", [False, True])
def test_short_path_nonterminal_end(garbage_padding):
    env, state, path = short_cartpole_case(garbage_padding)
    kw = dict(num_unroll_steps=3, td_steps=50, discount=GAMMA_CP, two_player=False)
    t = offpolicy_targets(env, state, path, jax.random.PRNGKey(0), **kw)
    # N' = N = 1; n_0 = min(50, 1) = 1, n_1 = 0.
    #   z^0 = u^1 + g v(s^1) = 1 + 0.997 * 2.0 = 2.994;  z^1 = v(s^1) = 2.0;  z^2 = z^3 = 0.
    # The clone steps the padding actions too (reward 1 each); those rewards are cut to 0.
    u = [0.5, 0.5]
    assert_targets(t, value=[2.994, 2.0, 0.0, 0.0], reward=[0, 1, 0, 0],
                   policy=[[0.25, 0.75], u, u, u], mask=[1, 1, 0, 0], actions=[0, 1, None, None])
    t = offpolicy_targets(env, state, path, jax.random.PRNGKey(0), bootstrap="network", **kw)
    # raw_values: z^0 = 1 + 0.997 * 1.5 = 2.4955;  z^1 = 1.5.
    np.testing.assert_allclose(t.value, [2.4955, 1.5, 0.0, 0.0], rtol=1e-6)


def test_short_path_random_actions_past_end():
    env, state, path = short_cartpole_case()
    kw = dict(num_unroll_steps=3, td_steps=50, discount=GAMMA_CP, two_player=False)
    acts = np.asarray(over_keys(env, state, path, 16, **kw).actions)
    assert acts.dtype == np.int32 and acts.shape == (16, 4)
    assert np.all(acts[:, 0] == 0) and np.all(acts[:, 1] == 1)  # unused entry, greedy a^1
    tail = acts[:, 2:]
    assert np.all((tail >= 0) & (tail < env.num_actions))
    assert np.any(tail != PAD_ACTION)  # random, not the padding action
    assert len({tuple(r) for r in tail}) > 1  # depends on the key


# ---------------------------------------------------------------------------------------------
# 3./4. TicTacToe: two players, discount 1, values and rewards from the mover's view.
#
# Start board (X = +1 = player 0, O = -1 = player 1), X to move:
#     X O .        cells 0 1 2
#     . O .              3 4 5
#     . . X              6 7 8

BOARD = [1, -1, 0, 0, -1, 0, 0, 0, 1]
TTT_P = np.eye(9, dtype=np.float32)[[6, 2, 3, 5, 7]] * 0.5 + 0.5 / 9  # distinct, sums to 1
U9 = np.full(9, 1 / 9)


def ttt_case(actions, values):
    env = TICTACTOE
    state = env.state_from(jnp.asarray(BOARD))
    path = make_path(actions, len(actions), values, policies=TTT_P[: len(actions)],
                     num_actions=9, two_player=True)
    return env, state, path


def ttt_targets(env, state, path, td, key=0, k=4):
    return offpolicy_targets(env, state, path, jax.random.PRNGKey(key), num_unroll_steps=k,
                             td_steps=td, discount=1.0, two_player=True)


X_WINS = [6, 2, 3, 5, 7]  # X@6, O@2, X@3 completes column 0 (0, 3, 6); then absorbing
X_VALUES = [0.1, -0.2, 0.3, 0.9, 0.5, 0.6]  # v(s^3) = 0.9 at the terminal node must be dropped


def test_tictactoe_mover_wins_rewards():
    env, state, path = ttt_case(X_WINS, X_VALUES)
    assert int(state.current_player) == 0 and not bool(state.done)
    rewards, done = clone_rollout(env, state, path.actions)
    # Move 3 (X) wins: +20 to its mover; O's move 2 at cell 2 makes no line (row 0 has X at 0).
    np.testing.assert_allclose(rewards, [0, 0, 20, 0, 0])
    np.testing.assert_array_equal(done, [0, 0, 1, 1, 1])


@pytest.mark.parametrize("td, z", [
    # N' = 3 (the win), n_k = min(td, 3 - k); term i has sign (-1)^i, the bootstrap (-1)^{n_k}.
    # td 9: z^0 = u1 - u2 + u3 - v(s^3)=0 = 20 (X's view); z^1 = u2 - u3 + 0 = -20 (O's view);
    #       z^2 = u3 - 0 = 20; z^3 = v(s^3) = 0 (terminal); z^4 = 0 (past N').
    (9, [20.0, -20.0, 20.0, 0.0, 0.0]),
    # td 2: z^0 = u1 - u2 + v(s^2) = 0.3; z^1 = u2 - u3 + v(s^3)=0 = -20; z^2 (n=1) = u3 - 0 = 20.
    (2, [0.3, -20.0, 20.0, 0.0, 0.0]),
    # td 1: z^0 = u1 - v(s^1) = 0.2; z^1 = u2 - v(s^2) = -0.3; z^2 = u3 - v(s^3)=0 = 20.
    (1, [0.2, -0.3, 20.0, 0.0, 0.0]),
])
def test_tictactoe_mover_wins_targets(td, z):
    env, state, path = ttt_case(X_WINS, X_VALUES)
    t = ttt_targets(env, state, path, td)
    assert_targets(t, value=z, reward=[0, 0, 0, 20, 0],  # u^3 = 20 to X (the mover of move 3)
                   policy=[TTT_P[0], TTT_P[1], TTT_P[2], U9, U9],  # uniform at terminal s^3
                   mask=[1, 1, 1, 1, 0], actions=[0, 6, 2, 3, None])


def test_tictactoe_opponent_wins_is_negative():
    # X@5 (X: 0, 5, 8, no line: column 2 lacks cell 2), O@7 completes column 1 (1, 4, 7).
    env, state, path = ttt_case([5, 7, 3, 6, 2], [0.1, -0.2, 0.3, 0.4, 0.5, 0.6])
    rewards, done = clone_rollout(env, state, path.actions)
    np.testing.assert_allclose(rewards, [0, 20, 0, 0, 0])  # +20 to O, the mover of move 2
    np.testing.assert_array_equal(done, [0, 1, 1, 1, 1])
    t = ttt_targets(env, state, path, td=9)
    # N' = 2: z^0 = u1 - u2 + v(s^2)=0 = -20 for X (to move at s^0); z^1 = u2 - 0 = +20 for O.
    assert_targets(t, value=[-20.0, 20.0, 0.0, 0.0, 0.0], reward=[0, 0, 20, 0, 0],
                   policy=[TTT_P[0], TTT_P[1], U9, U9, U9], mask=[1, 1, 1, 0, 0],
                   actions=[0, 5, 7, None, None])


ILLEGAL = [6, 8, 3, 5, 7]  # X@6, then O@8: occupied by X -> illegal, terminal no-op, reward 0
ILLEGAL_VALUES = [0.1, -0.2, 0.5, 0.7, 0.8, 0.9]


def test_tictactoe_illegal_move_is_absorbing():
    env, state, path = ttt_case(ILLEGAL, ILLEGAL_VALUES)
    before = snapshot(state)
    # The premise, by the env contract: the second move is illegal and ends the episode.
    s2 = env.step(env.step(state, jnp.int32(6)), jnp.int32(8))
    assert bool(s2.illegal_action) and bool(s2.terminated) and float(s2.reward) == 0.0
    rewards, done = clone_rollout(env, state, path.actions)
    np.testing.assert_allclose(rewards, [0, 0, 0, 0, 0])
    np.testing.assert_array_equal(done, [0, 1, 1, 1, 1])  # absorbing from the illegal step on

    t = ttt_targets(env, state, path, td=9)
    # N' = 2, s^2 is absorbing (value 0, although node_values[2] = 0.5):
    #   z^0 = u1 - u2 + v(s^2)=0 = 0   (with a bootstrap past the illegal step it would be 0.5)
    #   z^1 = u2 - v(s^2)=0 = 0        (it would be -0.5);  z^2 = 0;  z^3 = z^4 = 0.
    assert_targets(t, value=[0, 0, 0, 0, 0], reward=[0, 0, 0, 0, 0],
                   policy=[TTT_P[0], TTT_P[1], U9, U9, U9], mask=[1, 1, 1, 0, 0],
                   actions=[0, 6, 8, None, None])
    # td 1: z^0 = u1 - v(s^1) = 0.2 (s^1 is legal and live); z^1 = u2 - v(s^2)=0 = 0.
    np.testing.assert_allclose(ttt_targets(env, state, path, td=1).value, [0.2, 0, 0, 0, 0],
                               atol=1e-7)
    # Random actions past N' are in range for 9 actions and not always the padding action.
    tails = np.asarray(over_keys(env, state, path, 8, num_unroll_steps=4, td_steps=9,
                                 discount=1.0, two_player=True).actions[:, 3:])
    assert np.all((tails >= 0) & (tails < 9)) and np.any(tails != PAD_ACTION)
    # The real state is a value: cloning and replaying did not touch it.
    assert_same_state(state, before)
    np.testing.assert_array_equal(state.inner, BOARD)
    assert int(state.current_player) == 0 and int(state.step_count) == 4
    assert not bool(state.done) and not bool(state.illegal_action)


# ---------------------------------------------------------------------------------------------
# 5. Cartpole: 5 actions, reward 1 each, no termination, td 50 > N.


def test_cartpole_full_path_bootstraps_leaf():
    env = CARTPOLE
    state = env.state_from(jnp.zeros((4,)))
    values = [0.1, 0.2, 0.3, 0.4, 0.5, 2.0]
    path = make_path([1, 0, 1, 0, 1], 5, values, policies=two_way([0.6, 0.3, 0.7, 0.2, 0.8]))
    rewards, done = clone_rollout(env, state, path.actions)
    np.testing.assert_allclose(rewards, [1, 1, 1, 1, 1])
    np.testing.assert_array_equal(done, [0, 0, 0, 0, 0])  # alternating pushes stay upright
    t = offpolicy_targets(env, state, path, jax.random.PRNGKey(0), num_unroll_steps=5,
                          td_steps=50, discount=GAMMA_CP, two_player=False)
    # n_k = min(50, 5 - k) = 5 - k, bootstrap always at the leaf s^5 (v = 2.0); g = 0.997:
    # g^2 = 0.994009, g^3 = 0.991026973, g^4 = 0.988053892, g^5 = 0.985089730.
    #   z^0 = (1 + g + g^2 + g^3 + g^4) + 2 g^5 = 4.970089865 + 1.970179461 = 6.940269326
    #   z^1 = (1 + g + g^2 + g^3) + 2 g^4 = 3.982035973 + 1.976107784 = 5.958143757
    #   z^2 = (1 + g + g^2) + 2 g^3 = 2.991009 + 1.982053946 = 4.973062946
    #   z^3 = (1 + g) + 2 g^2 = 1.997 + 1.988018 = 3.985018
    #   z^4 = 1 + 2 g = 2.994;  z^5 = v(s^5) = 2.0
    assert_targets(
        t, value=[6.940269326, 5.958143757, 4.973062946, 3.985018, 2.994, 2.0],
        reward=[0, 1, 1, 1, 1, 1],
        policy=two_way([0.6, 0.3, 0.7, 0.2, 0.8]) + [[0.5, 0.5]],  # the leaf's is uniform
        mask=[1, 1, 1, 1, 1, 1], actions=[0, 1, 0, 1, 0, 1],
    )


# ---------------------------------------------------------------------------------------------
# 6. vmap and jit agree with single, eager calls; the replay extras round-trip.


def test_vmap_and_jit_match_single_calls():
    env, s_a, p_a = minigrid_case()
    # Row b: from (1,1) (after Down, Right), Down -> (2,1), then Down twice into the wall; N = 3,
    # no goal: a non-terminal end.
    s_b = env.step(env.step(s_a, jnp.int32(D)), jnp.int32(R))
    p_b = make_path([D, D, D, R, R, R], 3, [1.0, 2.0, 3.0, 4.0, 0, 0, 0], policies=two_way(
        [0.1, 0.2, 0.3]))
    kw = dict(num_unroll_steps=5, td_steps=2, discount=GAMMA_MG, two_player=False)
    keys = jax.random.split(jax.random.PRNGKey(3), 2)
    single = [eager_offpolicy_targets(env, s, p, k, **kw) for s, p, k in
              zip([s_a, s_b], [p_a, p_b], keys, strict=True)]
    # Row b by hand: N' = 3, n_k = min(2, 3 - k) = 2, 2, 1, 0: z = [g^2 3, g^2 4, g 4, 4, 0, 0].
    np.testing.assert_allclose(single[1].value, [0.956484 * 3, 0.956484 * 4, 0.978 * 4, 4, 0, 0],
                               rtol=1e-5)
    np.testing.assert_array_equal(single[1].mask, [1, 1, 1, 1, 0, 0])

    stack = lambda *xs: jax.tree.map(lambda *a: jnp.stack(a), *xs)
    states, paths = stack(s_a, s_b), stack(p_a, p_b)
    fn = lambda s, p, k: eager_offpolicy_targets(env, s, p, k, **kw)
    batched = jax.jit(jax.vmap(fn))(states, paths, keys)
    for b, (s, p, one) in enumerate(zip([s_a, s_b], [p_a, p_b], single, strict=True)):
        jitted = offpolicy_targets(env, s, p, keys[b], **kw)  # the module's jitted wrapper
        for name in OffPolicyTargets._fields:
            np.testing.assert_allclose(getattr(batched, name)[b], getattr(one, name), rtol=1e-6,
                                       err_msg=f"vmap {name}[{b}]")
            np.testing.assert_allclose(getattr(jitted, name), getattr(one, name), rtol=1e-6,
                                       err_msg=f"jit {name}[{b}]")


def test_targets_round_trip_through_the_replay_buffer():
    """OffPolicyTargets is the one pytree the buffer stores: written at (slot, t) and gathered
    back, every field comes back unchanged with its shape and dtype."""
    from offzero import replay

    env, state, path = minigrid_case()
    t = offpolicy_targets(env, state, path, jax.random.PRNGKey(0), num_unroll_steps=5,
                          td_steps=7, discount=GAMMA_MG, two_player=False)
    template = OffPolicyTargets.zeros(5, env.num_actions)
    for name in OffPolicyTargets._fields:
        assert getattr(template, name).shape == getattr(t, name).shape, name
        assert getattr(template, name).dtype == getattr(t, name).dtype, name
    buf = replay.init(3, 4, env.observation_shape, env.num_actions, template)
    buf, slots = replay.allocate(buf, jnp.ones((1,), bool))
    one = lambda x: jnp.asarray(x)[None]
    buf = replay.write_step(
        buf, slots, jnp.array([2]), jnp.ones((1,), bool), one(state.observation), jnp.array([1]),
        jnp.zeros((1,)), jnp.zeros((1,)), jnp.full((1, env.num_actions), 0.5), jnp.zeros((1,), int),
        one(state.legal_action_mask), jax.tree.map(one, t))
    back = replay.gather_extras(buf, slots, jnp.array([2]))
    assert isinstance(back, OffPolicyTargets)
    for name in OffPolicyTargets._fields:
        np.testing.assert_array_equal(getattr(back, name)[0], getattr(t, name), err_msg=name)
    untouched = replay.gather_extras(buf, slots, jnp.array([1]))
    assert not np.asarray(untouched.mask).any()


def self_play_move(cfg):
    """The trainer's state after init and its jitted self-play move (offzero.selfplay)."""
    from offzero.selfplay import make_self_play
    from offzero.train import make_train

    trainer = make_train(cfg)
    move = jax.jit(make_self_play(cfg, trainer.env, trainer.net, trainer.policy))
    return trainer, trainer.init(jax.random.PRNGKey(0)), move


@pytest.mark.parametrize("clone", ["before", "after"])
def test_self_play_clones_the_configured_state(clone):
    """The stored simulated rewards are the greedy actions replayed from s_t ("before") or from
    s_t+1 ("after", the paper's Algorithm 2 as written). Four MiniGrid(3) envs one step from the
    goal, so the two choices give different rewards whenever the real move reaches the goal."""
    from offzero.config import Config, resolve

    cfg = resolve(Config(env="minigrid", n=3, variant="m0off", num_envs=4, buffer_size=8,
                         batch_size=4, seeds=1, offpolicy_clone=clone))
    trainer, ts, move = self_play_move(cfg)
    env = trainer.env
    near = jax.vmap(lambda _: env.step(env.reset(jax.random.PRNGKey(0)), jnp.int32(1)))(
        jnp.arange(4))  # position (0, 1)
    near = near.replace(inner=jnp.tile(jnp.array([2, 1], jnp.int32), (4, 1)),
                        observation=jax.vmap(env._observe)(jnp.tile(jnp.array([2, 1]), (4, 1))))
    ts = ts.replace(env_state=near)
    new, _ = move(ts, jax.random.PRNGKey(3))
    buf = new.buffer
    differ = 0
    for e in range(4):
        slot = int(ts.slots[e])
        t = int(near.step_count[e])
        ex = jax.tree.map(lambda v, slot=slot, t=t: np.asarray(v[slot, t]), buf.extras)
        real = jax.tree.map(lambda x, e=e: x[e], near)
        after = env.step(real, jnp.int32(buf.actions[slot, t]))
        live = ex.mask[1:]
        raw = {name: np.asarray(clone_rollout(env, start, jnp.asarray(ex.actions[1:]))[0])
               for name, start in (("before", real), ("after", after))}
        np.testing.assert_allclose(ex.reward[1:], np.where(live, raw[clone], 0.0))
        differ += not np.allclose(raw["before"], raw["after"])
    assert differ > 0  # the test can tell the two choices apart


# the "full" case is the control (the chain breaks without the cut); slow-marked for time
@pytest.mark.parametrize("path", [pytest.param("full", marks=pytest.mark.slow), "unroll"])
def test_offpolicy_path_unroll_stops_the_look_ahead_at_k(path):
    """``offpolicy_path=unroll`` keeps K greedy actions, as Algorithm 2 steps its clone K times:
    then n_k = K - k, and with no reward on the way (MiniGrid 6x6 from the start, 10 moves from
    the goal, K = td_steps = 7) z^k = discount * z^(k+1) all along the path. The whole path
    ("full") bootstraps z^k from node k + 7, which breaks that chain."""
    from offzero.config import Config, resolve

    cfg = resolve(Config(env="minigrid", n=6, variant="m0off", num_envs=4, buffer_size=8,
                         batch_size=4, seeds=1, offpolicy_path=path))
    _, ts, move = self_play_move(cfg)
    new, _ = move(ts, jax.random.PRNGKey(3))
    z = np.stack([np.asarray(new.buffer.extras.value[int(ts.slots[e]), 0])
                  for e in range(4)])  # [E, K+1]
    assert np.all(np.asarray(new.buffer.extras.reward[:, 0]) == 0.0)
    chain = np.isclose(z[:, :-1], cfg.discount * z[:, 1:], rtol=1e-5, atol=1e-6).all(axis=1)
    if path == "unroll":
        assert chain.all()
    else:
        assert not chain.all()
