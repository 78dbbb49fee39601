"""Library envs behind the env contract: pgx, gymnax and navix adapters, their names in the config
and the scripts, and a missing library answered in one line before anything is written."""

import runpy
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import offzero.envs.adapters as adapters
from offzero.config import DECAY_BOUNDARIES, Config, ConfigError, env_slug, game_of, resolve
from offzero.envs import check_env, make
from offzero.schedules import weights_at

ROOT = Path(__file__).parents[1]
RUN = ROOT / "experiments" / "run.py"


def _need(lib):
    return pytest.importorskip(lib, reason=f"the {lib} extra is not installed "
                                           f"(pip install -e \".[{lib}]\")")


def _step_all(env, state, actions):
    for a in actions:
        state = env.step(state, jnp.int32(a))
    return state


# ------------------------------------------------------------------ names, presets, missing libs
def test_library_env_names_resolve_to_presets_and_closest_games(monkeypatch):
    monkeypatch.setattr(adapters, "installed", lambda lib: True)
    c4 = resolve(Config(env="pgx:connect_four"))
    assert (c4.num_unroll_steps, c4.td_steps, c4.discount, c4.opponent) == (42, 42, 1.0, "ply2")
    assert game_of("pgx:connect_four") == "tictactoe" and game_of("pgx:othello") == "tictactoe"
    assert game_of("gymnax:CartPole-v1") == "cartpole" and game_of("navix:X") == "minigrid"
    assert resolve(Config(env="gymnax:CartPole-v1")).td_steps == 50  # the paper's Cartpole
    assert resolve(Config(env="navix:Navix-Empty-6x6-v0")).num_simulations == 5  # its MiniGrid
    assert resolve(Config(env="pgx:othello")).num_unroll_steps == 42  # pgx's fallback preset
    assert env_slug("pgx:connect_four") == "pgx-connect_four"
    # the decaying variants follow the closest paper game's boundaries
    cfg = resolve(Config(env="pgx:connect_four", variant="decay"))
    b1, _ = DECAY_BOUNDARIES["tictactoe"]
    w = weights_at(cfg, jnp.ones(4), jnp.asarray([0.0, 0.0, 1.0, 0.0]), jnp.int32(b1))
    assert float(w[2]) == 0.5
    with pytest.raises(ConfigError, match="decay_vp"):
        resolve(Config(env="pgx:connect_four", variant="decay_vp"))
    resolve(Config(env="gymnax:CartPole-v1", variant="decay_vp"))  # Cartpole's variant


@pytest.mark.parametrize("overrides,match", [
    (dict(env="pgx:go_chess"), "not supported; allowed: 2048"),
    (dict(env="pgx:sparrow_mahjong"), "not supported"),  # 3 players
    (dict(env="box2d:LunarLander"), "unknown; allowed: cartpole"),
    (dict(env="gymnax:../x"), "must be letters"),
    (dict(env="pgx:connect_four", opponent="expert"), "allowed: random, ply1"),
    (dict(env="pgx:connect_four", n=4), "n applies only"),
    (dict(env="gymnax:CartPole-v1", eval_second=True), "two-player"),
    (dict(env="pgx:connect_four", network="resnet"), "use network=fc"),
])
def test_bad_library_env_configs_are_one_line_errors(monkeypatch, overrides, match):
    monkeypatch.setattr(adapters, "installed", lambda lib: True)
    with pytest.raises(ConfigError, match=match) as err:
        resolve(Config(**overrides))
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("lib,env", [("pgx", "pgx:connect_four"), ("gymnax", "gymnax:CartPole-v1"),
                                     ("navix", "navix:Navix-Empty-5x5-v0")])
def test_a_missing_library_names_its_install_command_and_writes_nothing(
        monkeypatch, capsys, tmp_path, lib, env):
    monkeypatch.setattr(adapters, "installed", lambda name: name != lib)
    with pytest.raises(ConfigError, match=rf'pip install -e "\.\[{lib}\]"'):
        resolve(Config(env=env))
    with pytest.raises(ValueError, match="not installed"):
        make(env)
    main = runpy.run_path(str(RUN))["main"]
    out = tmp_path / "run"
    assert main([f"env={env}", f"out={out}"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f'pip install -e ".[{lib}]"' in err
    assert not out.exists()


def test_an_unknown_gymnax_id_is_answered_before_the_run_directory_exists(tmp_path):
    _need("gymnax")
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, str(RUN), "env=gymnax:NoSuchEnv-v0", f"out={out}"],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 2, proc.stderr
    assert "not a gymnax environment" in proc.stderr and not out.exists()


# ------------------------------------------------------------------------------------- pgx
@pytest.mark.parametrize("game,steps", [("tic_tac_toe", None), ("connect_four", 96)])
def test_pgx_games_pass_check_env(game, steps):
    _need("pgx")
    check_env(make(f"pgx:{game}"), num_steps=steps)


def test_pgx_stochastic_games_pass_check_env_and_replay_from_a_clone():
    _need("pgx")
    env = make("pgx:2048", max_episode_steps=40)  # truncated early so rollouts finish
    check_env(env, num_steps=96)
    step = jax.jit(env.step)
    state = _step_all(env, env.reset(jax.random.PRNGKey(3)), [0, 1, 2, 3])
    clone = jax.tree.map(jnp.copy, state)
    a, b = step(state, jnp.int32(0)), step(clone, jnp.int32(0))  # the same new tile
    assert all(np.array_equal(x, y) for x, y in
               zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))
    # the key moves on with every step, so the next chance event is a new draw
    assert not np.array_equal(np.asarray(a.inner["key"]), np.asarray(state.inner["key"]))
    check_env(make("pgx:backgammon", max_episode_steps=60), num_steps=128)  # dice, same mover


def test_pgx_first_mover_is_player_0_and_the_winner_gets_the_reward():
    _need("pgx")
    env = make("pgx:connect_four")
    starts = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), 16))
    assert (np.asarray(starts.current_player) == 0).all()
    pgx_first = np.asarray(starts.inner["pgx"].current_player)
    assert 0 < pgx_first.sum() < 16  # pgx drew both of its ids as first mover
    for k in (0, 1, 5):  # the first mover stacks column 0; the second column 1
        state = _step_all(env, env.reset(jax.random.PRNGKey(k)), [0, 1, 0, 1, 0, 1])
        assert int(state.current_player) == 0
        won = env.step(state, jnp.int32(0))
        assert bool(won.terminated) and float(won.reward) == 1.0
        mover = int(state.inner["pgx"].current_player)
        assert float(won.inner["pgx"].rewards[mover]) == 1.0
        assert float(won.inner["pgx"].rewards[1 - mover]) == -1.0


def test_pgx_illegal_moves_and_finished_games_follow_the_contract():
    _need("pgx")
    env = make("pgx:connect_four")
    state = _step_all(env, env.reset(jax.random.PRNGKey(0)), [3] * 6)  # column 3 full
    assert not bool(state.legal_action_mask[3])
    bad = jax.jit(env.step)(state, jnp.int32(3))
    assert bool(bad.terminated) and bool(bad.illegal_action) and float(bad.reward) == 0.0
    with pytest.raises(ValueError, match="out of range"):
        env.step(state, 7)


# ---------------------------------------------------------------------------------- gymnax
@pytest.mark.parametrize("game", ["CartPole-v1", "Catch-bsuite"])
def test_gymnax_envs_pass_check_env(game):
    _need("gymnax")
    env = make(f"gymnax:{game}")
    check_env(env, num_steps=64)


def test_gymnax_keeps_its_key_and_truncates_where_its_step_would():
    _need("gymnax")
    env = make("gymnax:CartPole-v1")
    assert env.max_episode_steps == 500 and env.observation_shape == (4,)
    with pytest.raises(ValueError, match="action space"):
        make("gymnax:Pendulum-v1")
    state = env.reset(jax.random.PRNGKey(1))
    nxt = env.step(state, jnp.int32(1))
    assert not np.array_equal(np.asarray(nxt.inner["key"]), np.asarray(state.inner["key"]))
    near_end = state.replace(step_count=jnp.int32(499))
    assert bool(env.step(near_end, jnp.int32(0)).truncated)


# ----------------------------------------------------------------------------------- navix
@pytest.mark.parametrize("game", ["Navix-Empty-5x5-v0", "Navix-Empty-Random-5x5-v0"])
def test_navix_envs_pass_check_env(game):
    _need("navix")
    env = make(f"navix:{game}", max_steps=20)
    check_env(env, num_steps=64)
    assert env.num_actions == 7 and env.observation_shape == (5, 5, 3)


def test_navix_reaches_the_goal_and_absorbs():
    _need("navix")
    env = make("navix:Navix-Empty-5x5-v0")
    assert env.max_episode_steps == 100  # navix.make's default
    state = _step_all(env, env.reset(jax.random.PRNGKey(0)), [2, 2, 1, 2])  # fwd fwd turn fwd
    assert not bool(state.done)
    goal = env.step(state, jnp.int32(2))
    assert bool(goal.terminated) and float(goal.reward) == 1.0 and int(goal.step_count) == 5
    again = env.step(goal, jnp.int32(2))
    assert float(again.reward) == 0.0 and int(again.step_count) == 5
    with pytest.raises(ValueError, match="not a navix environment"):
        make("navix:Navix-Nowhere-v0")
