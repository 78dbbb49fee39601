"""Where a trained TicTacToe agent loses: ``python experiments/ttt_probe.py RUN_DIR [games=256]``.

Restores every seed of a TicTacToe run from its newest checkpoint, plays ``games`` test games per
seed against the run's opponent (the expert) with the evaluation's own moves
(``Trainer.test_move``: MuZero first, temperature 0, the run's test noise unless
``eval_noise=false``) and classifies each of MuZero's moves by perfect play
(``opponents.minimax_values``):

- ``missed_win``: MuZero could win at once and did not;
- ``missed_block``: the expert threatened to win at once, MuZero could not win, and did not block;
- ``other_blunder``: any other move that turns a position perfect play does not lose into one
  it loses (in TicTacToe: letting the opponent build a fork);
- ``moves``: MuZero's moves, the denominator of the three rates.

It then asks the model what it knows about those threats. Over every position with X (MuZero) to
move, two or three marks each, no win for X and exactly one threat by O, it predicts the reward
of O's winning move (a real win is 20; the support caps what the head can say, ``support_cap``):

- ``reward_win_1``: one step from the real position after X's (non-blocking) move;
- ``reward_win_2``: two imagined steps from the position before it, as the search sees it;
- ``reward_other_1`` / ``reward_other_2``: the same for O's other moves (truly 0).

Prints, per seed, the loss rate, each kind of blunder per game and per move, and the model's
rewards. ``out=FILE`` writes them as JSON (never over an existing file).
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass

from offzero.cli import COMPILE_CACHE_HELP, guarded, help_text, wants_help
from offzero.config import key


@dataclass(frozen=True)
class ProbeKeys:
    """ttt_probe.py's keys."""

    games: int = key(256, "test games per seed", group="probe", ge=1, units="games")
    eval_noise: bool | None = key(None, "root noise in the test games; unset: the run's",
                                  group="probe")
    eval_seed: int = key(0, "which set of test-game keys", group="probe")
    out: str = key("", "also write the figures as JSON to this file (never overwritten)",
                   group="probe")
    compile_cache: str = key("", COMPILE_CACHE_HELP, group="probe")


def classify(boards, actions, movers, mask):
    """Counts of the kinds of MuZero moves. boards ``[G, T, 9]`` before each move, actions
    ``[G, T]``, movers ``[G, T]`` (0 = MuZero), mask ``[G, T]`` (the game was still running)."""
    import numpy as np

    from offzero.envs.opponents import board_code, minimax_values
    from offzero.envs.tictactoe import LINES

    values = minimax_values()
    codes = lambda b: np.asarray(board_code(b))
    ours = mask & (movers == 0)
    after = boards.copy()
    g, t = np.nonzero(ours)
    after[g, t, actions[g, t]] = 1
    before_value = values[codes(boards)]  # to MuZero (player 0, mark +1) who moves
    after_value = -values[codes(after)]  # the opponent moves next
    sums = boards[..., LINES].sum(-1)  # [G, T, 8]
    can_win = (sums == 2).any(-1)
    threat = sums == -2
    empty_of = np.where(boards[..., LINES] == 0, LINES, -1).max(-1)  # the empty cell of a line
    blocks = (threat & (empty_of == actions[..., None])).any(-1)
    won_now = (sums == 2) & (empty_of == actions[..., None])
    missed_win = ours & can_win & ~won_now.any(-1)
    missed_block = ours & ~can_win & threat.any(-1) & ~blocks
    blunder = ours & (before_value >= 0) & (after_value < 0)
    return dict(moves=int(ours.sum()), missed_win=int(missed_win.sum()),
                missed_block=int(missed_block.sum()),
                other_blunder=int((blunder & ~missed_win & ~missed_block).sum()),
                lost_position=int((ours & (before_value < 0)).sum()))


def threat_positions():
    """Index arrays of the model check: boards ``[P, 9]`` (X to move, one O threat, no X win),
    their threat cell ``[P]``, and every (board, X's non-blocking move a, O's move b) ``[Q, 3]``."""
    import itertools

    import numpy as np

    from offzero.envs.tictactoe import LINES

    boards = []
    for n in (2, 3):
        for xs in itertools.combinations(range(9), n):
            for os_ in itertools.combinations([c for c in range(9) if c not in xs], n):
                b = np.zeros(9, np.int8)
                b[list(xs)], b[list(os_)] = 1, -1
                sums = b[LINES].sum(-1)
                if (np.abs(sums) == 3).any() or (sums == 2).any() or (sums == -2).sum() != 1:
                    continue
                boards.append(b)
    boards = np.asarray(boards)
    line = LINES[np.argmax(boards[:, LINES].sum(-1) == -2, axis=-1)]  # [P, 3]
    threat = np.where(np.take_along_axis(boards, line, 1) == 0, line, -1).max(-1)
    triples = [(i, a, b) for i, board in enumerate(boards) for a in range(9) for b in range(9)
               if board[a] == 0 and a != threat[i] and board[b] == 0 and b != a]
    return boards, threat, np.asarray(triples, np.int32)


def main(argv: list[str]) -> int:
    if wants_help(argv):
        print(help_text(__doc__, ProbeKeys))
        return 0
    return guarded(lambda: _main(argv))


def _main(argv: list[str]) -> int:
    from offzero.cli import open_run
    from offzero.config import ConfigError

    run_dir, opts, cfg, variants = open_run(argv, ProbeKeys)
    if cfg.env != "tictactoe" or variants != [cfg.variant]:
        raise ConfigError(f"{run_dir} is not a run.py TicTacToe run of one variant "
                          f"(env={cfg.env}, variants {', '.join(variants)})")

    import jax
    import jax.numpy as jnp
    import numpy as np

    from offzero.checkpoint import CheckpointError
    from offzero.distributed import put_global
    from offzero.experiment import per_entry, restore_newest

    noise = cfg.eval_noise if opts.eval_noise is None else opts.eval_noise
    try:
        trainer, runs, keys, call, state, sharding = restore_newest(cfg, run_dir, [cfg.variant])
    except CheckpointError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    env = trainer.env
    n = opts.games

    def play(params, key):
        k_reset, key = jax.random.split(key)
        s = jax.vmap(env.reset)(jax.random.split(k_reset, n))

        def body(s, key):
            k_search, k_opp = jax.random.split(key)
            action = trainer.test_move(params, s, k_search, k_opp, noise)
            rec = (s.inner, action, s.current_player, ~s.done)
            nxt = jax.vmap(env.step)(s, action)
            lost = ~s.done & (s.current_player == 1) & (nxt.reward > 0)
            return nxt, (*rec, lost)

        _, rec = jax.lax.scan(body, s, jax.random.split(key, env.max_episode_steps))
        return rec

    test_keys = jax.vmap(lambda k: jax.random.fold_in(k, 2_000_000 + opts.eval_seed))(keys)
    if sharding is not None:
        test_keys = put_global(test_keys, sharding)
    rec = per_entry(play, sharding)(state.params, test_keys)
    boards, actions, movers, mask, lost = (np.swapaxes(np.asarray(x), 1, 2) for x in rec)

    from offzero.support import h_inv, support_to_scalar

    net = trainer.net
    positions, threat, triples = threat_positions()
    i, a, b = (jnp.asarray(triples[:, k]) for k in range(3))
    after = positions[triples[:, 0]].copy()
    after[np.arange(len(triples)), triples[:, 1]] = 1  # X's move, for real
    is_win = jnp.asarray(triples[:, 2] == threat[triples[:, 0]])
    observe = lambda bs, player: jax.vmap(lambda x: env.state_from(x, player).observation)(
        jnp.asarray(bs))

    def model_rewards(params):
        reward = lambda s, act: support_to_scalar(
            net.apply(params, s, act, method="dynamics")[1], cfg.support_size)
        s0 = net.apply(params, observe(positions, 0), method="represent")
        s1, _, _ = net.apply(params, s0[i], a, method="dynamics")  # imagined X move
        r2 = reward(s1, b)
        r1 = reward(net.apply(params, observe(after, 1), method="represent"), b)
        mean = lambda r, m: jnp.sum(jnp.where(m, r, 0.0)) / jnp.sum(m)
        return dict(reward_win_1=mean(r1, is_win), reward_other_1=mean(r1, ~is_win),
                    reward_win_2=mean(r2, is_win), reward_other_2=mean(r2, ~is_win))

    model = jax.tree.map(np.asarray, per_entry(model_rewards, sharding)(state.params))
    cap = float(h_inv(jnp.float32(cfg.support_size)))
    report = {"run_dir": str(run_dir), "checkpoint": int(call), "games": n, "eval_noise": noise,
              "support_cap": cap, "threat_positions": len(positions), "seeds": []}
    print(f"{run_dir}: checkpoint {call}, {n} games per seed, eval_noise={noise}; model check over "
          f"{len(positions)} threat positions (rewards up to {cap:.2f})")
    print("seed  loss   per game: missed_win missed_block other_blunder | per move: same | "
          "O's win reward 1 step (others) / 2 steps (others)")
    for i, r in enumerate(runs):
        c = classify(boards[i], actions[i], movers[i], mask[i])
        c.update(seed=r.seed, loss_rate=float(lost[i].any(-1).mean()),
                 **{k: float(v[i]) for k, v in model.items()})
        report["seeds"].append(c)
        per_game = [c[k] / n for k in ("missed_win", "missed_block", "other_blunder")]
        per_move = [c[k] / max(c["moves"], 1) for k in ("missed_win", "missed_block", "other_blunder")]
        print(f"{r.seed:>4}  {c['loss_rate']:.3f}   " + "  ".join(f"{x:.3f}" for x in per_game)
              + "  |  " + "  ".join(f"{x:.3f}" for x in per_move)
              + f"  |  {c['reward_win_1']:.2f} ({c['reward_other_1']:.2f}) / "
              f"{c['reward_win_2']:.2f} ({c['reward_other_2']:.2f})")
    total = {k: sum(s[k] for s in report["seeds"]) for k in
             ("moves", "missed_win", "missed_block", "other_blunder")}
    seeds = report["seeds"]
    avg = lambda k: np.mean([x[k] for x in seeds])
    print("all   " + f"{avg('loss_rate'):.3f}   " + "  ".join(
        f"{total[k] / (n * len(runs)):.3f}" for k in ("missed_win", "missed_block", "other_blunder"))
        + "  |  " + "  ".join(f"{total[k] / max(total['moves'], 1):.3f}"
                              for k in ("missed_win", "missed_block", "other_blunder"))
        + f"  |  {avg('reward_win_1'):.2f} ({avg('reward_other_1'):.2f}) / "
        f"{avg('reward_win_2'):.2f} ({avg('reward_other_2'):.2f})")
    if opts.out:
        with open(opts.out, "x") as fh:
            json.dump(report, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
