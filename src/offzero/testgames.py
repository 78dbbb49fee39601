"""Test games: how a seed's current parameters are scored (muzero-general's ``test`` worker).

``eval_episodes`` fresh games per seed and evaluation point, played with the parameters of the
state passed in (the ones at the end of that call), at temperature 0: the policy's
``test_action`` (for ``search=muzero`` the most visited root child), with the search's root
noise on when ``eval_noise`` (muzero-general keeps it on in its test games). In two-player
games MuZero is player 0 and moves first; ``opponent`` plays player 1. With ``eval_second`` a
second set of ``eval_episodes`` games has MuZero as player 1 (moving second), on keys of its
own, so the first set's games and metrics are the same with it on or off.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

from offzero.config import Config
from offzero.envs.opponents import get_opponent
from offzero.policies import SearchPolicy
from offzero.state import TrainState


def make_test_move(cfg: Config, env: Any, policy: SearchPolicy) -> Callable:
    """``test_move(params, states [n], search key, opponent key, noise=cfg.eval_noise,
    agent=0) -> actions [n]``: MuZero's test move and, in two-player games, the opponent's on
    its turns (MuZero plays player ``agent``)."""
    opponent = get_opponent(cfg.opponent, env) if env.num_players == 2 else None

    def test_move(params, state, k_search, k_opp, noise: bool = cfg.eval_noise, agent: int = 0):
        out = policy.search(params, k_search, state.observation, state.legal_action_mask, noise)
        action = policy.test_action(out)
        if opponent is not None:
            opp = jax.vmap(opponent)(state, jax.random.split(k_opp, action.shape[0]))
            action = jnp.where(state.current_player == agent, action, opp)
        return action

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
