"""Test games with MuZero moving second (``eval_second``): opt-in, on keys of their own, so the
first-mover games and the paper's columns are the same with it on or off."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from offzero.config import Config, resolve
from offzero.testgames import outcomes, side_outcomes
from offzero.train import make_train

SMALL = dict(network="fc", steps=10, eval_every=10, eval_episodes=6, num_simulations=4, batch_size=8,
             buffer_size=20)


def _evaluate(cfg, key):
    trainer = make_train(cfg)
    ts = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    return trainer, ts, jax.device_get(jax.jit(trainer.evaluate)(ts, key))


@pytest.mark.slow
def test_second_player_games_add_columns_and_leave_the_first_ones_alone():
    key = jax.random.PRNGKey(7)
    _, _, off = _evaluate(resolve(Config(env="tictactoe", **SMALL)), key)
    trainer, ts, on = _evaluate(resolve(Config(env="tictactoe", eval_second=True, **SMALL)), key)
    assert {k: off[k] for k in off} == {k: on[k] for k in off}  # the paper's columns unchanged
    assert set(on) - set(off) == {"win_first", "draw_first", "loss_first", "win_second",
                                  "draw_second", "loss_second", "muzero_reward_second",
                                  "opponent_reward_second"}
    assert on["win_first"] == on["win"] and on["loss_first"] == on["loss_rate"]
    for side in ("first", "second"):
        total = on[f"win_{side}"] + on[f"draw_{side}"] + on[f"loss_{side}"]
        assert abs(total - 1.0) < 1e-6
    # MuZero (agent=1) leaves player 0's moves to the opponent: the expert wins when it can
    env = trainer.env
    board = jnp.asarray([[1, 1, 0], [-1, -1, 0], [0, 0, 0]])  # X (player 0) to move, wins at 2
    states = jax.vmap(lambda _: env.state_from(board))(jnp.arange(4))
    keys = jax.random.split(jax.random.PRNGKey(1), 2)
    actions = trainer.test_move(ts.params, states, keys[0], keys[1], agent=1)
    assert (np.asarray(actions) == 2).all()


def test_outcomes_count_the_margin_between_the_sides():
    ret_agent = jnp.asarray([20.0, 0.0, 0.0, 1.0])
    ret_opp = jnp.asarray([0.0, 20.0, 0.0, 0.0])
    out = outcomes(ret_agent, ret_opp, True)
    assert (float(out["win"]), float(out["draw"]), float(out["loss_rate"])) == (0.5, 0.25, 0.25)
    sides = side_outcomes(out, outcomes(ret_opp, ret_agent, True))
    assert float(sides["win_second"]) == 0.25 and float(sides["loss_second"]) == 0.5


def test_second_player_games_with_a_pgx_game_and_the_ply_opponent():
    pytest.importorskip("pgx", reason='the pgx extra is not installed (pip install -e ".[pgx]")')
    cfg = resolve(Config(env="pgx:tic_tac_toe", eval_second=True, **SMALL))
    _, _, out = _evaluate(cfg, jax.random.PRNGKey(3))
    # an untrained MuZero against a player that wins when it can and blocks when it must
    assert out["loss_first"] + out["loss_second"] > 0
    assert out["muzero_reward_second"] <= 1.0 and out["opponent_reward_second"] <= 1.0
