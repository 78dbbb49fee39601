"""offzero's envs against the libraries' own: ``python experiments/parity.py [all|ttt|cartpole|minigrid]
[--games N] [--out FILE]``.

* ``ttt``: offzero's TicTacToe against pgx's ``tic_tac_toe`` over ``--games`` random games (the
  same uniformly random legal cell in both, cells row-major in both): at every step the legal
  masks, the player to move, the board (pgx's observation is the mover's marks then the
  opponent's), ``terminated``, the winner and the rewards (offzero gives the winner 20, pgx +1
  to the winner and -1 to the loser) must agree, and both games end on the same step.
* ``cartpole``: offzero's Cartpole against gymnax's ``CartPole-v1`` (``step_env``) from the same
  start states (gymnax's ``reset_env``, copied with ``Cartpole.state_from``), half the episodes
  random actions, half a balancing controller (pole angle plus angular velocity) with 5% random
  actions, so that episodes reach the 500-step limit: observations, rewards, termination and
  truncation (gymnax's ``is_truncated``) step by step.
* ``minigrid``: offzero's MiniGrid(n) against navix's ``Navix-Empty-(n+2)x(n+2)-v0`` where their
  semantics meet: navix's room is the n x n grid inside a wall, the agent starts in its top-left
  cell facing east, the goal is its bottom-right cell. offzero's Right is navix's forward facing
  east, its Down navix's forward facing south (a turn first when the agent faces the other way).
  Every sequence of 2n moves (n = 3) or ``--games`` random ones (n = 4, 6): the position after
  each move, the step the goal is reached and its reward (offzero 10, navix 1).

Every check is an exact comparison except Cartpole's observations (both compute in float32; the
largest difference is reported). Prints one line per check; ``--out`` writes them as JSON.
A missing library is a one-line error (exit 2).
"""

from __future__ import annotations

import argparse
import json
import sys

CHECKS = ("ttt", "cartpole", "minigrid")
LIBRARY = {"ttt": "pgx", "cartpole": "gymnax", "minigrid": "navix"}


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("check", nargs="?", default="all", choices=("all", *CHECKS))
    parser.add_argument("--games", type=int, default=1000, help="random games per check (>= 1)")
    parser.add_argument("--out", default="", help="also write the results as JSON here")
    return parser


def _random_legal(key, mask):
    import jax
    import jax.numpy as jnp

    return jax.random.categorical(key, jnp.where(mask, 0.0, -jnp.inf)).astype(jnp.int32)


def ttt_vs_pgx(games: int = 1000, seed: int = 0) -> dict:
    """offzero TicTacToe vs pgx tic_tac_toe over ``games`` random games; raises AssertionError
    naming the first mismatch, returns the counts."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from offzero.envs import TicTacToe, make

    ours, theirs = TicTacToe(), make("pgx:tic_tac_toe")

    def game(key):
        k_reset, key = jax.random.split(key)
        a, b = ours.reset(k_reset), theirs.reset(k_reset)

        def body(carry, k):
            a, b = carry
            action = _random_legal(k, a.legal_action_mask)
            na, nb = ours.step(a, action), theirs.step(b, action)
            raw, mover = nb.inner["pgx"], b.inner["pgx"].current_player
            board = a.inner.reshape(3, 3)
            mine, other = jnp.where(a.current_player == 0, 1, -1), jnp.where(a.current_player == 0, -1, 1)
            obs_ok = jnp.all(b.observation[..., 0] == (board == mine)) & jnp.all(
                b.observation[..., 1] == (board == other))
            live = ~a.done
            row = dict(
                live=live, mask=jnp.all(a.legal_action_mask == b.legal_action_mask) | ~live,
                player=(a.current_player == b.current_player) | ~live, obs=obs_ok | ~live,
                terminated=na.terminated == nb.terminated, done_before=a.done == b.done,
                reward=((na.reward == 20.0 * raw.rewards[mover]) & (nb.reward == raw.rewards[mover]))
                | ~live,
                loser=(raw.rewards[1 - mover] == -raw.rewards[mover]) | ~live,
                won=na.reward > 0, step=na.step_count, mark=a.current_player,
            )
            return (na, nb), row

        _, rows = jax.lax.scan(body, (a, b), jax.random.split(key, 9))
        return rows

    rows = jax.device_get(jax.jit(jax.vmap(game))(jax.random.split(jax.random.PRNGKey(seed), games)))
    for name in ("mask", "player", "obs", "terminated", "done_before", "reward", "loser"):
        bad = np.argwhere(~np.asarray(rows[name]))
        assert not len(bad), f"ttt vs pgx: {name} differs (game, step) {bad[0].tolist()}"
    won = np.asarray(rows["won"]) & np.asarray(rows["live"])
    x_wins = int((won & (np.asarray(rows["mark"]) == 0)).sum())
    o_wins = int((won & (np.asarray(rows["mark"]) == 1)).sum())
    lengths = np.asarray(rows["live"]).sum(axis=1)
    return dict(check="ttt vs pgx tic_tac_toe", games=games, steps=int(lengths.sum()),
                x_wins=x_wins, o_wins=o_wins, draws=games - x_wins - o_wins,
                length_min=int(lengths.min()), length_max=int(lengths.max()))


def cartpole_vs_gymnax(games: int = 1000, seed: int = 0) -> dict:
    """offzero Cartpole vs gymnax CartPole-v1 from the same start states (see module doc)."""
    import gymnax
    import jax
    import jax.numpy as jnp
    import numpy as np

    from offzero.envs import Cartpole

    ours, (env, params) = Cartpole(), gymnax.make("CartPole-v1")

    def episode(key, balance):
        k_reset, key = jax.random.split(key)
        _, g = env.reset_env(k_reset, params)
        a = ours.state_from(jnp.stack([g.x, g.x_dot, g.theta, g.theta_dot]))

        def body(carry, k):
            a, g, g_done = carry
            k_eps, k_act, k_env = jax.random.split(k, 3)
            ctrl = (g.theta + g.theta_dot + 0.1 * g.x + 0.3 * g.x_dot > 0).astype(jnp.int32)
            rand = jax.random.bernoulli(k_act).astype(jnp.int32)
            action = jnp.where(balance & (jax.random.uniform(k_eps) > 0.05), ctrl, rand)
            obs, g2, reward, term, _ = env.step_env(k_env, g, action, params)
            trunc = env.is_truncated(g2, params) & ~term
            na = ours.step(a, action)
            live = ~g_done
            row = dict(live=live, obs=jnp.max(jnp.abs(na.observation - obs)) * live,
                       reward=(na.reward == reward) | ~live, term=(na.terminated == term) | ~live,
                       trunc=(na.truncated == trunc) | ~live, truncated=trunc & live,
                       done_before=a.done == g_done)
            return (na, g2, g_done | term | trunc), row

        _, rows = jax.lax.scan(body, (a, g, jnp.zeros((), bool)), jax.random.split(key, 501))
        return rows

    keys = jax.random.split(jax.random.PRNGKey(seed), games)
    balance = jnp.arange(games) >= games // 2
    rows = jax.device_get(jax.jit(jax.vmap(episode))(keys, balance))
    for name in ("reward", "term", "trunc", "done_before"):
        bad = np.argwhere(~np.asarray(rows[name]))
        assert not len(bad), f"cartpole vs gymnax: {name} differs (episode, step) {bad[0].tolist()}"
    obs_diff = float(np.max(rows["obs"]))
    assert obs_diff < 1e-4, f"cartpole vs gymnax: observations differ by {obs_diff}"
    lengths = np.asarray(rows["live"]).sum(axis=1)
    return dict(check="cartpole vs gymnax CartPole-v1", episodes=games, steps=int(lengths.sum()),
                truncated_at_500=int(np.asarray(rows["truncated"]).sum()),
                max_obs_abs_diff=obs_diff, length_min=int(lengths.min()),
                length_max=int(lengths.max()))


def minigrid_vs_navix(games: int = 1000, seed: int = 0, sizes=(3, 4, 6)) -> list[dict]:
    """offzero MiniGrid(n) vs navix Empty-(n+2)x(n+2) where they meet (see module doc)."""
    import itertools

    import jax
    import jax.numpy as jnp
    import numpy as np

    from offzero.envs import MiniGrid, make

    out = []
    for n in sizes:
        ours, theirs = MiniGrid(n), make(f"navix:Navix-Empty-{n + 2}x{n + 2}-v0")
        if n == 3:
            seqs = np.asarray(list(itertools.product((0, 1), repeat=2 * n)), np.int32)
        else:
            seqs = np.asarray(jax.random.bernoulli(jax.random.PRNGKey(seed + n), 0.5,
                                                   (games, 2 * n)), np.int32)

        def play(moves, ours=ours, theirs=theirs):
            a, b = ours.reset(jax.random.PRNGKey(0)), theirs.reset(jax.random.PRNGKey(0))

            def body(carry, move):
                a, b, facing = carry  # facing: 0 east, 1 south
                turn = move == 0  # Down needs south, Right east
                need = jnp.where(turn, facing != 1, facing != 0)
                turned = theirs.step(b, jnp.where(turn, 1, 0).astype(jnp.int32))  # cw / ccw
                b1 = jax.tree.map(lambda x, y: jnp.where(need & ~a.done, x, y), turned, b)
                nb = theirs.step(b1, jnp.int32(2))  # forward
                nb = jax.tree.map(lambda x, y: jnp.where(a.done, y, x), nb, b)
                na = ours.step(a, move)
                pos = jax.tree.unflatten(theirs.treedef, list(nb.inner)).entities["player"].position[0]
                live = ~a.done
                row = dict(pos=jnp.all(pos == na.inner + 1) | ~live,
                           goal=(na.terminated == nb.terminated) | ~live,
                           reward=(na.reward == 10.0 * nb.reward) | ~live,
                           reached=na.terminated & live, navix_steps=nb.step_count)
                return (na, nb, jnp.where(turn, 1, 0)), row

            return jax.lax.scan(body, (a, b, jnp.int32(0)), moves)[1]

        rows = jax.device_get(jax.jit(jax.vmap(play))(jnp.asarray(seqs)))
        for name in ("pos", "goal", "reward"):
            bad = np.argwhere(~np.asarray(rows[name]))
            assert not len(bad), f"minigrid({n}) vs navix: {name} differs (sequence, move) {bad[0]}"
        out.append(dict(check=f"minigrid({n}) vs navix Navix-Empty-{n + 2}x{n + 2}-v0",
                        sequences=len(seqs), reached_goal=int(np.asarray(rows["reached"]).sum()),
                        max_navix_steps=int(np.max(rows["navix_steps"]))))
    return out


def main(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    if args.games < 1:
        print(f"error: --games={args.games} is out of range; allowed: >= 1", file=sys.stderr)
        return 2
    checks = CHECKS if args.check == "all" else (args.check,)
    from offzero.envs.adapters import install_hint, installed

    missing = [LIBRARY[c] for c in checks if not installed(LIBRARY[c])]
    if missing:
        print(f"error: parity needs {', '.join(missing)}: {install_hint(missing[0])}",
              file=sys.stderr)
        return 2
    results = []
    for check in checks:
        found = {"ttt": ttt_vs_pgx, "cartpole": cartpole_vs_gymnax, "minigrid": minigrid_vs_navix}[
            check](args.games)
        for r in found if isinstance(found, list) else [found]:
            print(json.dumps(r), flush=True)
            results.append(r)
    if args.out:
        with open(args.out, "w") as fh:
            json.dump({"command": " ".join(["python", *sys.argv]), "results": results}, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
