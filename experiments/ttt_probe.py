"""Where a trained TicTacToe agent loses: ``python experiments/ttt_probe.py RUN_DIR [games=256]``.

Restores every seed of a TicTacToe run from its newest checkpoint, plays ``games`` test games per
seed against the expert exactly as the evaluation does (MuZero first, temperature 0, the run's
test noise unless ``eval_noise=false``) and classifies each of MuZero's moves with perfect play
(``opponents.minimax_table``):

- ``missed_win``: MuZero could win at once and did not;
- ``missed_block``: the expert threatened to win at once, MuZero could not win, and did not block;
- ``other_blunder``: any other move that turns a position perfect play does not lose into one
  it loses (in TicTacToe: letting the opponent build a fork);
- ``moves``: MuZero's moves, the denominator of the three rates.

Prints, per seed, the loss rate and each kind of blunder per game and per move. ``out=FILE``
writes them as JSON (never over an existing file).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import sys
from pathlib import Path

KEYS = {"games": 256, "eval_noise": None, "eval_seed": 0, "out": ""}


def _negamax_values():
    """Value ``[3**9]`` of each board to the player to move: +1 win, 0 draw, -1 loss."""
    import numpy as np

    from offzero.envs.tictactoe import LINES

    lines = [tuple(line) for line in LINES.tolist()]

    @functools.cache
    def value(board: tuple[int, ...], mark: int) -> int:
        if any(board[a] == board[b] == board[c] == -mark for a, b, c in lines):
            return -1
        if 0 not in board:
            return 0
        return max(-value(board[:c] + (mark,) + board[c + 1:], -mark) for c in range(9)
                   if board[c] == 0)

    table = np.zeros(3**9, np.int8)
    for code in range(3**9):
        board = tuple(0 if d == 0 else (1 if d == 1 else -1)
                      for d in ((code // 3**c) % 3 for c in range(9)))
        balance = sum(board)
        if balance in (0, 1):
            table[code] = value(board, 1 if balance == 0 else -1)
    return table


def classify(boards, actions, movers, mask):
    """Counts of the kinds of MuZero moves. boards ``[G, T, 9]`` before each move, actions
    ``[G, T]``, movers ``[G, T]`` (0 = MuZero), mask ``[G, T]`` (the game was still running)."""
    import numpy as np

    from offzero.envs.tictactoe import LINES

    values = _negamax_values()
    codes = lambda b: np.sum(np.where(b == 1, 1, np.where(b == -1, 2, 0)) * 3 ** np.arange(9), -1)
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
    won_now = (sums == 2)[..., :] & (empty_of == actions[..., None])
    missed_win = ours & can_win & ~won_now.any(-1)
    missed_block = ours & ~can_win & threat.any(-1) & ~blocks
    blunder = ours & (before_value >= 0) & (after_value < 0)
    return dict(moves=int(ours.sum()), missed_win=int(missed_win.sum()),
                missed_block=int(missed_block.sum()),
                other_blunder=int((blunder & ~missed_win & ~missed_block).sum()),
                lost_position=int((ours & (before_value < 0)).sum()))


def main(argv: list[str]) -> int:
    if not argv or "=" in argv[0] or argv[0] in ("-h", "--help"):
        print(__doc__.strip())
        return 0 if argv and argv[0] in ("-h", "--help") else 2
    run_dir, opts = Path(argv[0]), dict(KEYS)
    for arg in argv[1:]:
        key, _, value = arg.partition("=")
        if key not in KEYS:
            print(f"error: unknown key {key!r}; allowed: {', '.join(KEYS)}", file=sys.stderr)
            return 2
        opts[key] = value if key == "out" else (value == "true" if key == "eval_noise" else int(value))

    from offzero.config import Config, ConfigError, resolve
    from offzero.distributed import configure_cpu_devices
    from offzero.experiment import saved_config

    try:
        saved = saved_config(run_dir)
        fields = {f.name for f in dataclasses.fields(Config) if not f.name.startswith("_")}
        cfg = resolve(Config(**{k: v for k, v in saved.items() if k in fields}))
    except (ConfigError, OSError, ValueError, TypeError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if cfg.env != "tictactoe" or saved.get("variant") != cfg.variant:
        print(f"error: {run_dir} is not a run.py TicTacToe run", file=sys.stderr)
        return 2
    configure_cpu_devices(cfg.cpu_devices, [cfg.seeds], 1)

    import jax
    import jax.numpy as jnp
    import numpy as np

    from offzero.checkpoint import CheckpointError
    from offzero.distributed import put_global
    from offzero.envs import opponents
    from offzero.experiment import per_entry, restore_newest
    from offzero.search import make_search

    noise = cfg.eval_noise if opts["eval_noise"] is None else opts["eval_noise"]
    try:
        trainer, runs, keys, call, state, sharding = restore_newest(cfg, run_dir, [cfg.variant])
    except CheckpointError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    env = trainer.env
    search = make_search(
        trainer.net, num_simulations=cfg.num_simulations, discount=cfg.discount, two_player=True,
        dirichlet_alpha=cfg.dirichlet_alpha, dirichlet_fraction=cfg.dirichlet_fraction,
        pb_c_init=cfg.pb_c_init, pb_c_base=cfg.pb_c_base, qtransform=cfg.qtransform,
        root_selection=cfg.root_selection)
    n = opts["games"]

    def play(params, key):
        k_reset, key = jax.random.split(key)
        s = jax.vmap(env.reset)(jax.random.split(k_reset, n))

        def body(s, key):
            k_search, k_opp = jax.random.split(key)
            out = search(params, k_search, s.observation, s.legal_action_mask, noise)
            ours = jnp.argmax(out.search_tree.children_visits[:, 0], -1).astype(jnp.int32)
            theirs = jax.vmap(opponents.expert)(s, jax.random.split(k_opp, n))
            action = jnp.where(s.current_player == 0, ours, theirs)
            rec = (s.inner, action, s.current_player, ~s.done)
            nxt = jax.vmap(env.step)(s, action)
            lost = ~s.done & (s.current_player == 1) & (nxt.reward > 0)
            return nxt, (*rec, lost)

        _, rec = jax.lax.scan(body, s, jax.random.split(key, env.max_episode_steps))
        return rec

    test_keys = jax.vmap(lambda k: jax.random.fold_in(k, 2_000_000 + opts["eval_seed"]))(keys)
    if sharding is not None:
        test_keys = put_global(test_keys, sharding)
    rec = per_entry(play, sharding)(state.params, test_keys)
    boards, actions, movers, mask, lost = (np.swapaxes(np.asarray(x), 1, 2) for x in rec)
    report = {"run_dir": str(run_dir), "checkpoint": int(call), "games": n, "eval_noise": noise,
              "seeds": []}
    print(f"{run_dir}: checkpoint {call}, {n} games per seed, eval_noise={noise}")
    print("seed  loss   per game: missed_win missed_block other_blunder | per move: same")
    for i, r in enumerate(runs):
        c = classify(boards[i], actions[i], movers[i], mask[i])
        c.update(seed=r.seed, loss_rate=float(lost[i].any(-1).mean()))
        report["seeds"].append(c)
        per_game = [c[k] / n for k in ("missed_win", "missed_block", "other_blunder")]
        per_move = [c[k] / max(c["moves"], 1) for k in ("missed_win", "missed_block", "other_blunder")]
        print(f"{r.seed:>4}  {c['loss_rate']:.3f}   " + "  ".join(f"{x:.3f}" for x in per_game)
              + "  |  " + "  ".join(f"{x:.3f}" for x in per_move))
    total = {k: sum(s[k] for s in report["seeds"]) for k in
             ("moves", "missed_win", "missed_block", "other_blunder")}
    print("all   " + f"{np.mean([s['loss_rate'] for s in report['seeds']]):.3f}   " + "  ".join(
        f"{total[k] / (n * len(runs)):.3f}" for k in ("missed_win", "missed_block", "other_blunder")))
    if opts["out"]:
        with open(opts["out"], "x") as fh:
            json.dump(report, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
