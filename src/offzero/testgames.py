"""Test games: how a seed's current parameters are scored (muzero-general's ``test`` worker).

``eval_episodes`` fresh games per seed and evaluation point, played with the parameters of the
state passed in (the ones at the end of that call), at temperature 0: the policy's
``test_action`` (for ``search=muzero`` the most visited root child), with the search's root
noise on when ``eval_noise`` (muzero-general keeps it on in its test games). In two-player
games MuZero is player 0 and moves first; ``opponent`` plays player 1. With ``eval_second`` a
second set of ``eval_episodes`` games has MuZero as player 1 (moving second), on keys of its
own, so the first set's games and metrics are the same with it on or off.

With ``eval_lanes=T > 0`` the test games are not a phase after the call but T extra lanes of
self-play's search (T more with ``eval_second``; :class:`TestLanes`, stepped by
:func:`make_lanes_step` inside every self-play move, as muzero-general's test worker plays
beside its self-play workers): each lane plays one test game after another, each move with the
learner's parameters of that moment (``TrainState.params``, also with ``actor_lag``), and an
evaluation reports the test games that finished during the call (:func:`close_evaluation`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import mctx
from flax import struct

from offzero.config import Config
from offzero.envs.core import restart_finished
from offzero.envs.opponents import get_opponent
from offzero.policies import SearchPolicy
from offzero.state import TrainState


def make_test_action(cfg: Config, env: Any, policy: SearchPolicy) -> Callable:
    """``test_action(out, states [n], opponent key, agent) -> actions [n]``: MuZero's test move
    from the search output ``out`` and, in two-player games, the opponent's on its turns
    (MuZero plays player ``agent``: an int or ``[n]``)."""
    opponent = get_opponent(cfg.opponent, env) if env.num_players == 2 else None

    def test_action(out: mctx.PolicyOutput, state, k_opp, agent=0):
        action = policy.test_action(out)
        if opponent is not None:
            opp = jax.vmap(opponent)(state, jax.random.split(k_opp, action.shape[0]))
            action = jnp.where(state.current_player == agent, action, opp)
        return action

    return test_action


def make_test_move(cfg: Config, env: Any, policy: SearchPolicy) -> Callable:
    """``test_move(params, states [n], search key, opponent key, noise=cfg.eval_noise,
    agent=0) -> actions [n]``: MuZero's test move and, in two-player games, the opponent's on
    its turns (MuZero plays player ``agent``)."""
    test_action = make_test_action(cfg, env, policy)

    def test_move(params, state, k_search, k_opp, noise: bool = cfg.eval_noise, agent: int = 0):
        out = policy.search(params, k_search, state.observation, state.legal_action_mask, noise)
        return test_action(out, state, k_opp, agent)

    return test_move


def outcomes(ret_agent: jax.Array, ret_opp: jax.Array, two_player: bool) -> dict:
    """The metrics of finished test games from each side's summed rewards ``[n]``: the mean
    return and, for two players, win/draw/loss rates and the paper's muzero_reward /
    opponent_reward. A game is won when MuZero's rewards sum to more than the opponent's (the
    rewards go to the player who moved; in offzero's TicTacToe only a winner scores)."""
    result = dict(eval_return=jnp.mean(ret_agent))
    if two_player:
        margin = ret_agent - ret_opp
        result.update(
            win=jnp.mean(margin > 0), loss_rate=jnp.mean(margin < 0), draw=jnp.mean(margin == 0),
            muzero_reward=jnp.mean(ret_agent), opponent_reward=jnp.mean(ret_opp),
        )
    return result


def side_outcomes(first: dict, second: dict) -> dict:
    """The per-side columns of ``eval_second``: W/D/L with MuZero moving first (the same games
    as ``win``/``draw``/``loss_rate``) and second, and the second set's rewards."""
    out = {f"{k}_first": first[v] for k, v in (("win", "win"), ("draw", "draw"), ("loss", "loss_rate"))}
    out.update({f"{k}_second": second[v] for k, v in (("win", "win"), ("draw", "draw"),
                                                      ("loss", "loss_rate"))})
    out.update(muzero_reward_second=second["muzero_reward"],
               opponent_reward_second=second["opponent_reward"])
    return out


def make_play(cfg: Config, env: Any, test_move: Callable) -> Callable:
    """``play(params, key, agent) -> (MuZero's summed rewards [n], the opponent's [n])`` of
    ``eval_episodes`` test games in which MuZero is player ``agent``."""
    v_reset, v_step = jax.vmap(env.reset), jax.vmap(env.step)

    def play(params, key, agent: int = 0):
        n = cfg.eval_episodes
        k_reset, key = jax.random.split(key)
        state = v_reset(jax.random.split(k_reset, n))
        zeros = jnp.zeros((n,), jnp.float32)

        def cond(carry):
            state, *_, t = carry
            return jnp.any(~state.done) & (t < env.max_episode_steps)

        def body(carry):
            state, ret_agent, ret_opp, key, t = carry
            key, k_search, k_opp = jax.random.split(key, 3)
            action = test_move(params, state, k_search, k_opp, agent=agent)
            agent_moves = state.current_player == agent
            nxt = v_step(state, action)
            ret_agent = ret_agent + jnp.where(agent_moves, nxt.reward, 0.0)
            ret_opp = ret_opp + jnp.where(agent_moves, 0.0, nxt.reward)
            return nxt, ret_agent, ret_opp, key, t + 1

        _, ret_agent, ret_opp, _, _ = jax.lax.while_loop(
            cond, body, (state, zeros, zeros, key, jnp.zeros((), jnp.int32)))
        return ret_agent, ret_opp

    return play


def make_evaluate(cfg: Config, env: Any, test_move: Callable) -> Callable:
    """``evaluate(ts: TrainState, key) -> dict`` of the test-game metrics (:func:`outcomes`;
    with ``eval_second``, :func:`side_outcomes` too)."""
    play = make_play(cfg, env, test_move)
    two_player = env.num_players == 2

    def evaluate(ts: TrainState, key):
        result = outcomes(*play(ts.params, key), two_player)
        if cfg.eval_second and two_player:
            second = outcomes(*play(ts.params, jax.random.fold_in(key, 2), 1), True)
            result.update(side_outcomes(result, second))
        return result

    return evaluate


@struct.dataclass
class TestLanes:
    """The test games that play beside self-play with ``eval_lanes`` (:func:`num_lanes` of
    them, each field ``[T]`` but ``last``): every lane plays one test game after another, and
    sums the games it finishes until the call's evaluation (:func:`close_evaluation`)."""

    env_state: Any  # the env's State of each lane's running game
    agent: jax.Array  # the player MuZero is: 0 (first half), 1 (eval_second's half)
    ret_agent: jax.Array  # MuZero's rewards so far in the running game
    ret_opp: jax.Array  # the opponent's
    sums: dict  # over the games finished since the last evaluation: games, agent, opp, win, draw, loss
    last: dict  # the last evaluation's results, repeated by one that finds no finished game


def num_lanes(cfg: Config, env: Any) -> int:
    """``eval_lanes`` lanes, twice that with ``eval_second`` in a two-player env."""
    return cfg.eval_lanes * (2 if cfg.eval_second and env.num_players == 2 else 1)


def _empty_sums(T: int) -> dict:
    return {k: jnp.zeros((T,), jnp.float32) for k in ("games", "agent", "opp", "win", "draw", "loss")}


def init_lanes(cfg: Config, env: Any, key) -> TestLanes:
    """Fresh games in every lane, nothing finished yet (the results NaN until a game is)."""
    T = num_lanes(cfg, env)
    zeros = jnp.zeros((T,), jnp.float32)
    lanes = TestLanes(
        env_state=jax.vmap(env.reset)(jax.random.split(key, T)),
        agent=(jnp.arange(T) >= cfg.eval_lanes).astype(jnp.int32), ret_agent=zeros,
        ret_opp=zeros, sums=_empty_sums(T), last={})
    nan = jax.tree.map(lambda x: jnp.full((), jnp.nan, jnp.float32), lane_results(cfg, env, lanes))
    nan.pop("eval_games")
    return lanes.replace(last=nan)


def make_lanes_step(cfg: Config, env: Any, policy: SearchPolicy) -> Callable:
    """``step(lanes, out, key) -> lanes``: one move of every lane from the search output
    ``out [T]`` at the lanes' states: the test action (the opponent's on its turns), the env
    step, the rewards summed per side; a finished game goes into the lane's sums and a fresh
    game starts in the lane."""
    test_action = make_test_action(cfg, env, policy)
    v_step = jax.vmap(env.step)

    def step(lanes: TestLanes, out: mctx.PolicyOutput, key) -> TestLanes:
        k_opp, k_reset = jax.random.split(key)
        state = lanes.env_state
        action = test_action(out, state, k_opp, lanes.agent)
        agent_moves = state.current_player == lanes.agent
        nxt = v_step(state, action)
        ret_agent = lanes.ret_agent + jnp.where(agent_moves, nxt.reward, 0.0)
        ret_opp = lanes.ret_opp + jnp.where(agent_moves, 0.0, nxt.reward)
        done = nxt.done
        margin = ret_agent - ret_opp
        new = dict(games=1.0, agent=ret_agent, opp=ret_opp, win=margin > 0, draw=margin == 0,
                   loss=margin < 0)
        sums = {k: v + jnp.where(done, new[k], 0.0) for k, v in lanes.sums.items()}
        return lanes.replace(env_state=restart_finished(env, k_reset, done, nxt),
                             ret_agent=jnp.where(done, 0.0, ret_agent),
                             ret_opp=jnp.where(done, 0.0, ret_opp), sums=sums)

    return step


def _side(sums: dict, lo: int, hi: int, two_player: bool) -> dict:
    """:func:`outcomes` of the games that lanes ``lo..hi-1`` summed (NaN if none)."""
    total = {k: jnp.sum(v[lo:hi]) for k, v in sums.items()}
    per = lambda k: total[k] / total["games"]
    result = dict(eval_return=per("agent"))
    if two_player:
        result.update(win=per("win"), loss_rate=per("loss"), draw=per("draw"),
                      muzero_reward=per("agent"), opponent_reward=per("opp"))
    return result


def lane_results(cfg: Config, env: Any, lanes: TestLanes) -> dict:
    """The metrics of the games in the lanes' sums, as the serial test games report them
    (:func:`outcomes`, with ``eval_second`` :func:`side_outcomes` of the two halves; NaN where
    a half finished none), and ``eval_games``, how many there are."""
    two_player, T = env.num_players == 2, cfg.eval_lanes
    result = _side(lanes.sums, 0, T, two_player)
    if cfg.eval_second and two_player:
        result.update(side_outcomes(result, _side(lanes.sums, T, 2 * T, True)))
    result["eval_games"] = jnp.sum(lanes.sums["games"])
    return result


def close_evaluation(cfg: Config, env: Any, lanes: TestLanes) -> tuple[TestLanes, dict]:
    """The evaluation at the end of a call: :func:`lane_results` of the games finished during
    it, each figure that no finished game gives (NaN) repeated from the last evaluation, and
    the sums emptied for the next call."""
    result = lane_results(cfg, env, lanes)
    games = result.pop("eval_games")
    result = {k: jnp.where(jnp.isnan(v), lanes.last[k], v) for k, v in result.items()}
    lanes = lanes.replace(sums=_empty_sums(lanes.agent.shape[0]), last=result)
    return lanes, dict(result, eval_games=games)
