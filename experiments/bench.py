"""Benchmarks. ``python experiments/bench.py envs [--quick] [--out bench.json]``.

Subcommands (one function each, registered in ``SUBCOMMANDS``; add ``search``/``train`` there):

* ``envs``: env steps per second of the JAX envs under ``jit(vmap(...))`` + ``lax.scan`` with
  ``AutoReset`` (so envs keep running), and of gymnasium's numpy-vectorised CartPole-v1
  (``CartPoleVectorEnv`` via ``make_vec(..., vectorization_mode="vector_entry_point")``), at
  several numbers of parallel envs, in one process.

Counting: an *env step* is a move applied to a live (unfinished) env. Steps that only reset a
finished env (AutoReset's step after ``done``, gymnasium's next-step autoreset) are not counted,
for JAX and gymnasium alike. TicTacToe vs the expert: each scan iteration is an agent move
(uniformly random legal cell) followed by the expert's reply when the game is still on; both
moves are env steps (plies).

Random numbers: the agent's random actions come from uniforms pre-drawn outside the timed call,
as gymnasium gets pre-drawn actions. The expert draws its own random cell with its key inside
the scan (part of the cost). Resets: "pool" = ``AutoReset.step_from``, the scan runs over
blocks of ``REFRESH_EVERY`` steps and draws start states (``vmap(env.reset)`` of fresh keys)
for all envs once per block; "key" = ``AutoReset.step`` with a new key per env per step, i.e.
an ``env.reset`` for every env at every step (threefry then dominates). The shortest Cartpole
episode is 8 steps, so with 8-step blocks no Cartpole or MiniGrid(6) start is ever reused
(``reused_starts`` counts reuses; TicTacToe reuses, but its reset is deterministic anyway).
"env axis last": ``vmap(..., out_axes=-1)`` keeps each observation component contiguous over
envs, which XLA's CPU loops handle better for Cartpole (not for the other two).

Times are medians over ``--reps`` repetitions after a warm-up run; compile time
(``.lower().compile()``) is reported apart and excluded.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from offzero.envs import AutoReset, expert, make

REFRESH_EVERY = 8  # steps per block sharing one draw of start states ("pool" resets)


def _pick_legal(mask: jax.Array, u16: jax.Array, axis: int) -> jax.Array:
    """The ``floor(u * count)``-th legal action, u = ``u16 / 2**16``, per env: ``[N]``.

    ``mask`` is ``[N, A]`` (``axis = 0``) or ``[A, N]`` (``axis = -1``); ``u16`` is ``[N]``.
    Exactly uniform for 2 legal actions, within 1e-4 of uniform for up to 9.
    """
    a_axis = 1 if axis == 0 else 0
    count = jnp.sum(mask, axis=a_axis, dtype=jnp.int32)
    k = jnp.expand_dims((u16.astype(jnp.int32) * count) >> 16, a_axis)
    first = jnp.cumsum(mask, axis=a_axis, dtype=jnp.int32) > k
    return jnp.argmax(first, axis=a_axis).astype(jnp.int32)


def _where_env(cond: jax.Array, a: Any, b: Any, axis: int) -> Any:
    """Leaf-wise ``where(cond, a, b)`` for batched trees, ``cond`` ``[N]`` on batch ``axis``."""
    def pick(x, y):
        shape = (-1,) + (1,) * (x.ndim - 1) if axis == 0 else (1,) * (x.ndim - 1) + (-1,)
        return jnp.where(cond.reshape(shape), x, y)

    return jax.tree.map(pick, a, b)


def _jax_program(name: str, num_envs: int, reset_mode: str,
                 axis: int) -> tuple[Callable, Any]:
    """A jitted ``run(states, u16 [T, N], key) -> (states, env_steps, reused_starts)``.

    ``T`` must be a multiple of ``REFRESH_EVERY``: the scan runs over blocks of that many steps.
    ``reset_mode``: "key" = ``AutoReset.step`` with a fresh key per env per step (an
    ``env.reset`` for every env at every step); "pool" = ``AutoReset.step_from`` with start
    states drawn for all envs once per block (an env that finishes takes its pending start
    state; ``reused_starts`` counts resets that found it already taken).
    ``axis``: where ``vmap`` puts the env axis in the state leaves, 0 (``[N, ...]``) or -1
    (``[..., N]``: each observation component contiguous over envs, which XLA's CPU loops
    vectorise better for Cartpole).
    """
    env = make(name, n=6) if name == "minigrid" else make(name)
    auto = AutoReset(env)
    vmap = functools.partial(jax.vmap, out_axes=axis)
    vreset = vmap(env.reset)
    versus_expert = name == "tictactoe"

    def body(carry, xs, fresh):
        states, taken, count, reused = carry  # taken, count, reused: [N] per env
        u16, key_t = xs
        k_reset, k_opp = jax.random.split(key_t)
        done = states.done
        actions = _pick_legal(states.legal_action_mask, u16, axis)
        if reset_mode == "key":
            states = vmap(auto.step, in_axes=(axis, 0, 0))(
                states, actions, jax.random.split(k_reset, num_envs))
        else:
            reused = reused + (done & taken)
            taken = taken | done
            states = vmap(auto.step_from, in_axes=(axis, 0, axis))(states, actions, fresh)
        count = count + ~done
        if versus_expert:  # the expert (player 1) replies if the game is still on
            replies = jax.vmap(expert, in_axes=(axis, 0))(
                states, jax.random.split(k_opp, num_envs))
            turn = ~states.done & (states.current_player == 1)
            moved = vmap(env.step, in_axes=(axis, 0))(states, replies)
            states = _where_env(turn, moved, states, axis)
            count = count + turn
        return (states, taken, count, reused), None

    def block(carry, xs):
        """``REFRESH_EVERY`` steps sharing one draw of start states (no per-step branch)."""
        u16, key = xs
        fresh_key, key = jax.random.split(key)
        fresh = vreset(jax.random.split(fresh_key, num_envs)) if reset_mode == "pool" else None
        states, _, count, reused = carry
        carry = (states, jnp.zeros((num_envs,), jnp.bool_), count, reused)
        steps = functools.partial(body, fresh=fresh)
        carry, _ = jax.lax.scan(steps, carry, (u16, jax.random.split(key, u16.shape[0])))
        return carry, None

    def run(states, u16, key):
        blocks = u16.reshape(-1, REFRESH_EVERY, num_envs)
        zeros = jnp.zeros((num_envs,), jnp.int32)
        init = (states, jnp.zeros((num_envs,), jnp.bool_), zeros, zeros)
        (states, _, count, reused), _ = jax.lax.scan(
            block, init, (blocks, jax.random.split(key, blocks.shape[0])))
        return states, jnp.sum(count), jnp.sum(reused)

    states = jax.jit(vreset)(jax.random.split(jax.random.PRNGKey(0), num_envs))
    return jax.jit(run, donate_argnums=0), states


def bench_jax(name: str, num_envs: int, num_steps: int, reps: int,
              reset_mode: str = "pool", axis: int = 0) -> dict[str, Any]:
    """Median env steps/s of ``name`` over ``reps`` runs of ``num_steps`` scan steps."""
    num_steps = -(-num_steps // REFRESH_EVERY) * REFRESH_EVERY  # whole blocks
    run, states = _jax_program(name, num_envs, reset_mode, axis)
    rng = np.random.default_rng(0)
    # Pre-drawn random numbers for the agent's actions, as gymnasium gets pre-drawn actions.
    shape = (num_steps, num_envs)
    draws = [jnp.asarray(rng.integers(0, 2**16, shape, dtype=np.uint16)) for _ in range(reps + 1)]
    key = jax.random.PRNGKey(1)
    t0 = time.perf_counter()
    compiled = run.lower(states, draws[0], key).compile()
    compile_s = time.perf_counter() - t0
    states, _, _ = jax.block_until_ready(compiled(states, draws[0], key))  # warm-up
    times, counts, reused = [], [], 0
    for r in range(reps):
        key = jax.random.PRNGKey(2 + r)
        t0 = time.perf_counter()
        states, count, again = jax.block_until_ready(compiled(states, draws[r + 1], key))
        times.append(time.perf_counter() - t0)
        counts.append(int(count))
        reused += int(again)
    layout = "" if axis == 0 else ", env axis last"
    return {"impl": f"jax ({reset_mode} reset{layout})", "env": name, "num_envs": num_envs,
            "env_axis": axis,
            "num_steps": num_steps, "reps": reps, "compile_s": compile_s,
            "median_s": statistics.median(times), "env_steps": statistics.median(counts),
            "reused_starts": reused,
            "steps_per_s": statistics.median(c / t for c, t in zip(counts, times, strict=True))}


def bench_gymnasium(num_envs: int, num_steps: int, reps: int) -> dict[str, Any]:
    import gymnasium

    envs = gymnasium.make_vec("CartPole-v1", num_envs=num_envs,
                              vectorization_mode="vector_entry_point")
    envs.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, 2, size=(num_steps, num_envs))
    done = np.zeros(num_envs, bool)
    times, counts = [], []
    for _ in range(reps + 1):  # the first is a warm-up
        count = 0
        t0 = time.perf_counter()
        for t in range(num_steps):
            count += num_envs - int(done.sum())  # steps right after done only reset
            _, _, terminated, truncated, _ = envs.step(actions[t])
            done = terminated | truncated
        times.append(time.perf_counter() - t0)
        counts.append(count)
    times, counts = times[1:], counts[1:]
    envs.close()
    return {"impl": f"gymnasium {type(envs.unwrapped).__name__}", "env": "cartpole",
            "num_envs": num_envs, "num_steps": num_steps, "reps": reps, "compile_s": 0.0,
            "median_s": statistics.median(times), "env_steps": statistics.median(counts),
            "steps_per_s": statistics.median(c / t for c, t in zip(counts, times, strict=True))}


def _machine() -> dict[str, Any]:
    return {"jax": jax.__version__, "device": str(jax.devices()[0].device_kind),
            "backend": jax.default_backend(), "cpu_count": os.cpu_count(),
            "platform": platform.platform(), "python": sys.version.split()[0]}


def _table(rows: list[dict[str, Any]]) -> str:
    head = f"{'env':<10} {'impl':<38} {'N':>6} {'steps/s':>14} {'median s':>9} {'compile s':>9}"
    if not rows:
        return head
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['env']:<10} {r['impl']:<38} {r['num_envs']:>6} "
                     f"{r['steps_per_s']:>14,.0f} {r['median_s']:>9.3f} {r['compile_s']:>9.2f}")
    return "\n".join(lines)


def _merge_json(path: str, key: str, value: Any) -> None:
    data = {}
    if os.path.exists(path):
        with open(path) as f:
            data = json.load(f)
    data[key] = value
    with open(path, "w") as f:
        json.dump(data, f, indent=2)


def cmd_envs(args: argparse.Namespace) -> None:
    sizes = [1, 64, 1024] if args.quick else [1, 64, 1024, 8192]
    steps = args.steps or (100 if args.quick else 1000)
    # (env, reset mode, env axis); the env-axis-last layout only helps Cartpole (measured).
    cases = [("cartpole", "pool", -1), ("cartpole", "pool", 0), ("cartpole", "key", 0),
             ("minigrid", "pool", 0), ("tictactoe", "pool", 0)]
    rows = []
    print(_table([]))
    for n in sizes:
        for name, reset_mode, axis in cases:
            rows.append(bench_jax(name, n, steps, args.reps, reset_mode, axis))
            print(_table(rows[-1:]).splitlines()[-1], flush=True)
        rows.append(bench_gymnasium(n, steps, args.reps))
        print(_table(rows[-1:]).splitlines()[-1], flush=True)
    print()
    print(_table(rows))
    rate = {(r["impl"], r["env"], r["num_envs"]): r["steps_per_s"] for r in rows}
    gym_impl = next(r["impl"] for r in rows if r["impl"].startswith("gymnasium"))
    summary = {}
    for n in sizes:
        for impl in sorted({r["impl"] for r in rows if r["impl"].startswith("jax")}):
            if (impl, "cartpole", n) in rate:
                summary[f"cartpole {impl} / gymnasium, N={n}"] = (
                    rate[(impl, "cartpole", n)] / rate[(gym_impl, "cartpole", n)])
    print("\n" + "\n".join(f"{k}: {v:.2f}x" for k, v in summary.items()))
    _merge_json(args.out, "envs", {
        "command": " ".join(["python"] + sys.argv), "machine": _machine(), "num_steps": steps,
        "counting": "env steps = moves applied to live envs (reset-only steps excluded); "
                    "tictactoe = agent random-legal move + expert reply, both counted",
        "results": rows, "summary": summary,
    })
    print(f"wrote {args.out} (key 'envs')")


SUBCOMMANDS: dict[str, tuple[Callable[[argparse.Namespace], None], str]] = {
    "envs": (cmd_envs, "env steps/s: JAX envs vs gymnasium's vectorised CartPole"),
}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    envs = sub.add_parser("envs", help=SUBCOMMANDS["envs"][1])
    envs.add_argument("--quick", action="store_true", help="sizes 1, 64, 1024; 100 steps")
    envs.add_argument("--steps", type=int, default=None, help="scan steps per repetition")
    envs.add_argument("--reps", type=int, default=3, help="timed repetitions (median)")
    envs.add_argument("--out", default="bench.json", help="JSON file, merged under 'envs'")
    args = parser.parse_args(argv)
    SUBCOMMANDS[args.command][0](args)


if __name__ == "__main__":
    main()
