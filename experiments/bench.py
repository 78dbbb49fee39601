"""Benchmarks. ``python experiments/bench.py {envs,search,train,run,all} [--quick] [--out bench.json]``.

Subcommands (one function each, registered in ``SUBCOMMANDS``; each merges its own key into the
JSON file, other keys are kept; ``all`` runs envs, search, train, run in that order, each in a
fresh process):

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
"N devices": the same program with the env axis split over ``--host-devices`` XLA CPU devices
(default one per core, via ``jax_num_cpu_devices``); jit partitions it, results are
bit-identical, and each device runs its half on its own core. Gymnasium's numpy env uses one
core, so these rows compare the whole machine against gymnasium; the 1-device rows compare
one stream of kernels against it.

Times are medians over ``--reps`` repetitions after a warm-up run; compile time
(``.lower().compile()``) is reported apart and excluded.

Library envs (``--library-envs``, default every one whose library is installed of
pgx:tic_tac_toe, pgx:connect_four, gymnax:CartPole-v1, navix:Navix-Empty-5x5-v0): two rows per
env and size in the same process, the same program shape for both: ``jit`` of a ``lax.scan``
over ``--steps`` steps of ``vmap`` over N envs, actions uniformly random among the legal ones
(pre-drawn uniforms), each side resetting finished episodes its own way: "offzero adapter" =
``AutoReset(adapter).step`` (a reset from a fresh key selected where the state was finished),
"<library> own step" = the library's stepping as its docs use it: pgx's ``step`` wrapped in
``pgx.experimental.auto_reset``, gymnax's ``env.step`` and navix's ``env.step`` (both reset by
themselves). Counting there: every env of every scan step (``N * steps``), resets included, for
both rows alike; ``vs_library`` in the summary is the adapter's rate over the library's.

* ``search``: root searches per second of the compiled search (``jit`` of ``make_search(...)``,
  root noise on, the whole ``PolicyOutput`` incl. the tree returned) with the Cartpole preset's
  network (freshly initialised weights) at 5, 25 and 50 simulations over ``B`` roots (Cartpole
  start states). One repetition = ``--calls`` back-to-back calls with fresh keys; searches/s =
  ``B * calls / time``, median over ``--reps`` repetitions after one warm-up call.

* ``train``: the vmapped training loop, ``jit(vmap(trainer.run), donate_argnums=0)``, per game
  preset (cartpole, minigrid n=6, tictactoe) and variant (muzero: on-policy targets only;
  m0offv: plus the off-policy greedy-path value targets, which cost a greedy path, extension
  searches, a cloned-env replay per move and a second unroll per train step), at several seed
  counts (default 1, 4, 10, 32) and, with ``--num-envs``, numbers of parallel self-play games per
  seed (the train steps per move follow, so the paper's ratio holds). ``steps`` is 10**6 so
  training never stops; ``eval_every`` sets the train steps per
  call (``moves_per_call * train_ratio * num_envs``). Warm-up calls run until every seed has
  trained (the buffer holds a finished game), then ``--calls`` timed calls; train and env steps
  are the counters' increments (``TrainState.train_step`` / ``env_steps``), so steps skipped
  while waiting for games are never counted. Per seed: train steps/s; aggregate: seeds x that;
  wall time per 1k train steps = time for every seed to advance 1000 train steps. Peak RSS is
  the process's ``ru_maxrss`` after each game (cumulative over everything run before).
  ``vs_muzero_general`` compares the aggregate train steps/s (10 seeds) to muzero-general's
  measured figures on this machine (``MUZERO_GENERAL_TRAIN_STEPS_PER_S``). ``--cpu-devices N``
  splits the CPU into N single-threaded devices first, as ``run.py``'s ``cpu_devices`` does, and
  runs each device's block of seeds on its own (``per_entry``; seed counts that N does not divide
  run unsharded on one single-threaded device); its results go under ``train_cpu_devices_N``.

* ``run``: ``experiments/run.py`` itself, as a user runs it, in fresh processes per game (10 seeds):
  seconds from process start to the "compiled" line (the training program compiled: the first
  call starts at once, its first move trains as soon as a game has finished, and the evaluation
  programs compile while it runs) and to the
  first progress line with a train step (the end of the first call: an upper bound) of the
  paper's full-length run (the child is stopped there), then a whole run of ``--steps`` train
  steps for its wall time and peak RSS (``ru_maxrss`` from ``wait4``), against muzero-general's
  21 s and ~3.5 GB. Both are repeated ``--reps`` times (3; quick 1) in fresh processes: medians
  are reported, every repetition is kept in ``*_reps``.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any

SECTIONS = {
    "envs": "env steps/s: JAX envs vs gymnasium's vectorised CartPole",
    "search": "searches/s of the compiled search at 5/25/50 simulations",
    "train": "train/env steps/s of the vmapped training loop per game and variant",
    "run": "run.py as a user runs it: time to first train step, wall, peak RSS",
    "all": "envs, search, train, run in order",
    "pool": "medians over the train sections of several bench JSON files",
}


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    envs = sub.add_parser("envs", help=SECTIONS["envs"])
    envs.add_argument("--quick", action="store_true", help="sizes 1, 64, 1024; 100 steps")
    envs.add_argument("--steps", type=int, default=None, help="scan steps per repetition")
    envs.add_argument("--reps", type=int, default=3, help="timed repetitions (median)")
    envs.add_argument("--library-envs", default=None,
                      help="comma list of library envs to time against their library's own step "
                           "(default: those of LIBRARY_ENVS whose library is installed; 'none')")
    envs.add_argument("--skip-native", action="store_true",
                      help="only the library-env rows (not offzero's own envs nor gymnasium)")
    envs.add_argument("--host-devices", type=int, default=os.cpu_count() or 1,
                      help="XLA CPU devices to split the env axis over (default: one per core; "
                           "1 = single-device rows only)")
    search = sub.add_parser("search", help=SECTIONS["search"])
    search.add_argument("--quick", action="store_true", help="B in 1,20; 5 calls per repetition")
    search.add_argument("--sizes", default=None, help="roots per call B, comma list (1,20,256)")
    search.add_argument("--sims", default="5,25,50", help="simulations, comma list")
    search.add_argument("--reps", type=int, default=None, help="timed repetitions (median; 5, quick 3)")
    search.add_argument("--calls", type=int, default=None, help="calls per repetition (10, quick 5)")
    train = sub.add_parser("train", help=SECTIONS["train"])
    train.add_argument("--quick", action="store_true",
                       help="cartpole only, seeds 1,4, 60 train steps per call, 3 timed calls")
    train.add_argument("--seeds", default=None, help="seed counts, comma list (1,4,10,32)")
    train.add_argument("--games", default=None,
                       help="comma list of cartpole,minigrid,tictactoe or library envs (pgx:<id>, ...)")
    train.add_argument("--variants", default="muzero,m0offv", help="comma list of variants")
    train.add_argument("--num-envs", default=None,
                       help="parallel self-play games per seed, comma list (default: preset)")
    train.add_argument("--eval-every", type=int, default=None,
                       help="train steps per call (300)")
    train.add_argument("--calls", type=int, default=None, help="timed calls (median; 5)")
    train.add_argument("--cpu-devices", type=int, default=1,
                       help="split the CPU into N single-threaded devices (run.py's cpu_devices; "
                            "results go under the key train_cpu_devices_N)")
    run = sub.add_parser("run", help=SECTIONS["run"])
    run.add_argument("--quick", action="store_true", help="minigrid only, 100 steps")
    run.add_argument("--games", default=None, help="comma list of cartpole,minigrid,tictactoe")
    run.add_argument("--variants", default="muzero", help="comma list of variants")
    run.add_argument("--seeds", type=int, default=10, help="seeds per run (10)")
    run.add_argument("--steps", type=int, default=None, help="train steps of the whole run (200)")
    run.add_argument("--reps", type=int, default=None,
                     help="fresh-process repetitions per game (median; 3, quick 1)")
    every = sub.add_parser("all", help=SECTIONS["all"])
    every.add_argument("--quick", action="store_true", help="--quick for every section")
    pool = sub.add_parser("pool", help=SECTIONS["pool"])
    pool.add_argument("files", nargs="+", help="bench JSON files with train sections")
    for p in (envs, search, train, run, every, pool):
        p.add_argument("--out", default="bench.json",
                       help="JSON file; the section's key is replaced, other keys kept")
    return parser


if __name__ == "__main__":  # a bad argument is answered before JAX loads
    _parser().parse_args()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from offzero.config import Config, resolve  # noqa: E402
from offzero.distributed import configure_cpu_devices  # noqa: E402
from offzero.envs import AutoReset, expert, make  # noqa: E402
from offzero.experiment import per_entry, run_sharding, seed_keys  # noqa: E402
from offzero.search import make_search  # noqa: E402
from offzero.train import make_network, make_train  # noqa: E402

REFRESH_EVERY = 8  # steps per block sharing one draw of start states ("pool" resets)
LIBRARY_ENVS = ("pgx:tic_tac_toe", "pgx:connect_four", "gymnax:CartPole-v1",
                "navix:Navix-Empty-5x5-v0")

# muzero-general's train steps/s measured on this machine (1 seed). It was measured on MiniGrid
# 3x3 only; that figure is used for the MiniGrid n=6 preset as well.
MUZERO_GENERAL_TRAIN_STEPS_PER_S = {"cartpole": 6.2, "minigrid": 17.8, "tictactoe": 17.7}
MUZERO_GENERAL_NOTE = ("muzero-general train steps/s on this machine: Cartpole 6.2, MiniGrid 3x3 "
                       "17.8 (used for MiniGrid n=6 too), TicTacToe 17.7")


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


def _env_sharding(num_devices: int, axis: int, ndim: int) -> jax.sharding.NamedSharding:
    """Splits the env axis (``axis`` 0 or -1 of an ``ndim``-d leaf) over ``num_devices``."""
    mesh = jax.sharding.Mesh(np.asarray(jax.devices()[:num_devices]), ("env",))
    spec = [None] * ndim
    spec[axis] = "env"
    return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec(*spec))


def bench_jax(name: str, num_envs: int, num_steps: int, reps: int,
              reset_mode: str = "pool", axis: int = 0, devices: int = 1) -> dict[str, Any]:
    """Median env steps/s of ``name`` over ``reps`` runs of ``num_steps`` scan steps.

    ``devices > 1``: the same program with the env axis of the states and of the pre-drawn
    action numbers split over that many (host) devices; jit partitions it (the envs never
    interact, only the two step counters are summed across devices). Bit-identical results.
    """
    num_steps = -(-num_steps // REFRESH_EVERY) * REFRESH_EVERY  # whole blocks
    run, states = _jax_program(name, num_envs, reset_mode, axis)
    rng = np.random.default_rng(0)
    # Pre-drawn random numbers for the agent's actions, as gymnasium gets pre-drawn actions.
    shape = (num_steps, num_envs)
    draws = [jnp.asarray(rng.integers(0, 2**16, shape, dtype=np.uint16)) for _ in range(reps + 1)]
    if devices > 1:
        states = jax.tree.map(
            lambda x: jax.device_put(x, _env_sharding(devices, axis, x.ndim)), states)
        draws = [jax.device_put(d, _env_sharding(devices, -1, 2)) for d in draws]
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
    layout += f", {devices} devices" if devices > 1 else ""
    return {"impl": f"jax ({reset_mode} reset{layout})", "env": name, "num_envs": num_envs,
            "env_axis": axis, "devices": devices,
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


def _library_steps(env_id: str) -> tuple[Any, Callable, Callable, Callable, Callable]:
    """``(adapter, our_init, our_step, their_init, their_step)`` for one env each: ``init(key)``,
    ``step(state, u16, key)`` with the action the ``u16``-th fraction of the legal ones."""
    adapter = make(env_id)
    auto = AutoReset(adapter)
    lib = env_id.split(":")[0]
    pick = lambda mask, u16: _pick_legal(mask[None], u16[None], 0)[0]
    our_step = lambda s, u16, key: auto.step(s, pick(s.legal_action_mask, u16), key)
    all_legal = jnp.ones((adapter.num_actions,), jnp.bool_)
    if lib == "pgx":
        from pgx.experimental import auto_reset

        raw = adapter.env
        stepped = auto_reset(raw.step, raw.init)
        return (adapter, adapter.reset, our_step, raw.init,
                lambda s, u16, key: stepped(s, pick(s.legal_action_mask, u16), key))
    if lib == "gymnax":
        raw, params = adapter.env, adapter.params
        return (adapter, adapter.reset, our_step, lambda key: raw.reset(key, params)[1],
                lambda s, u16, key: raw.step(key, s, pick(all_legal, u16), params)[1])
    raw = adapter.env  # navix: the Timestep is the state

    def navix_step(ts, u16, key):
        with jax.numpy_rank_promotion("allow"):
            return raw.step(ts, pick(all_legal, u16))

    def navix_init(key):
        with jax.numpy_rank_promotion("allow"):
            return raw.reset(key)

    return adapter, adapter.reset, our_step, navix_init, navix_step


def _scan_program(init: Callable, step: Callable, num_envs: int) -> tuple[Callable, Any]:
    """A jitted ``run(states, u16 [T, N], key) -> states``: ``T`` vmapped steps of ``N`` envs."""
    vstep = jax.vmap(step)

    def run(states, u16, key):
        def body(states, xs):
            u, k = xs
            return vstep(states, u, jax.random.split(k, num_envs)), None

        return jax.lax.scan(body, states, (u16, jax.random.split(key, u16.shape[0])))[0]

    states = jax.jit(jax.vmap(init))(jax.random.split(jax.random.PRNGKey(0), num_envs))
    return jax.jit(run), states


def bench_library(env_id: str, num_envs: int, num_steps: int, reps: int) -> list[dict[str, Any]]:
    """Two rows: the adapter of ``env_id`` and its library's own step, timed alike (module doc)."""
    adapter, our_init, our_step, their_init, their_step = _library_steps(env_id)
    lib = env_id.split(":")[0]
    rng = np.random.default_rng(0)
    draws = [jnp.asarray(rng.integers(0, 2**16, (num_steps, num_envs), dtype=np.uint16))
             for _ in range(reps + 1)]
    rows = []
    for impl, init, step in (("offzero adapter (AutoReset)", our_init, our_step),
                             (f"{lib} own step ({_OWN_RESET[lib]})", their_init, their_step)):
        run, states = _scan_program(init, step, num_envs)
        key = jax.random.PRNGKey(1)
        t0 = time.perf_counter()
        compiled = run.lower(states, draws[0], key).compile()
        compile_s = time.perf_counter() - t0
        states = jax.block_until_ready(compiled(states, draws[0], key))  # warm-up
        times = []
        for r in range(reps):
            t0 = time.perf_counter()
            states = jax.block_until_ready(compiled(states, draws[r + 1], jax.random.PRNGKey(2 + r)))
            times.append(time.perf_counter() - t0)
        count = num_envs * num_steps
        rows.append({"impl": impl, "env": env_id, "num_envs": num_envs, "num_steps": num_steps,
                     "reps": reps, "compile_s": compile_s, "median_s": statistics.median(times),
                     "env_steps": count, "devices": 1,
                     "steps_per_s": statistics.median(count / t for t in times)})
    return rows


_OWN_RESET = {"pgx": "pgx.experimental.auto_reset", "gymnax": "env.step auto-resets",
              "navix": "env.step auto-resets"}


def _library_env_list(arg: str | None) -> list[str]:
    from offzero.envs.adapters import installed

    if arg is None:
        return [e for e in LIBRARY_ENVS if installed(e.split(":")[0])]
    return [] if arg == "none" else [e for e in arg.split(",") if e]


def _machine() -> dict[str, Any]:
    return {"jax": jax.__version__, "device": str(jax.devices()[0].device_kind),
            "backend": jax.default_backend(), "cpu_count": os.cpu_count(),
            "platform": platform.platform(), "python": sys.version.split()[0],
            "loadavg_1_5_15": list(os.getloadavg())}


def _peak_rss_mb() -> float:
    """Peak resident set size of this process so far (``ru_maxrss`` is KiB on Linux), MB."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _table(rows: list[dict[str, Any]]) -> str:
    head = f"{'env':<24} {'impl':<48} {'N':>6} {'steps/s':>14} {'median s':>9} {'compile s':>9}"
    if not rows:
        return head
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['env']:<24} {r['impl']:<48} {r['num_envs']:>6} "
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
    # Must run before JAX creates its CPU backend: one XLA host device per core, so that the
    # env axis can be split over the cores (one device = one stream of kernels).
    jax.config.update("jax_num_cpu_devices", args.host_devices)
    ndev = len(jax.devices())
    sizes = [1, 64, 1024] if args.quick else [1, 64, 1024, 8192]
    steps = args.steps or (100 if args.quick else 1000)
    # (env, reset mode, env axis, devices); env axis last only helps Cartpole (measured).
    cases = [("cartpole", "pool", -1, 1), ("cartpole", "pool", 0, 1), ("cartpole", "key", 0, 1),
             ("minigrid", "pool", 0, 1), ("tictactoe", "pool", 0, 1)]
    if ndev > 1:
        cases += [("cartpole", "pool", -1, ndev), ("minigrid", "pool", 0, ndev),
                  ("tictactoe", "pool", 0, ndev)]
    rows = []
    library_envs = _library_env_list(args.library_envs)
    if args.skip_native:
        cases = []
    print(_table([]))
    for n in sizes:
        for name, reset_mode, axis, devices in cases:
            if n % devices:
                continue
            rows.append(bench_jax(name, n, steps, args.reps, reset_mode, axis, devices))
            print(_table(rows[-1:]).splitlines()[-1], flush=True)
        if not args.skip_native:
            rows.append(bench_gymnasium(n, steps, args.reps))
            print(_table(rows[-1:]).splitlines()[-1], flush=True)
        for env_id in library_envs:
            for row in bench_library(env_id, n, steps, args.reps):
                rows.append(row)
                print(_table([row]).splitlines()[-1], flush=True)
    print()
    print(_table(rows))
    rate = {(r["impl"], r["env"], r["num_envs"]): r["steps_per_s"] for r in rows}
    gym_impl = next((r["impl"] for r in rows if r["impl"].startswith("gymnasium")), None)
    summary = {}
    for n in sizes:
        for impl in sorted({r["impl"] for r in rows if r["impl"].startswith("jax")}):
            if (impl, "cartpole", n) in rate:
                summary[f"cartpole {impl} / gymnasium, N={n}"] = (
                    rate[(impl, "cartpole", n)] / rate[(gym_impl, "cartpole", n)])
        for env_id in library_envs:
            ours, theirs = [r["steps_per_s"] for r in rows
                            if r["env"] == env_id and r["num_envs"] == n]
            summary[f"{env_id} offzero adapter / {env_id.split(':')[0]} own step, N={n}"] = (
                ours / theirs)
    print("\n" + "\n".join(f"{k}: {v:.2f}x" for k, v in summary.items()))
    _merge_json(args.out, "envs", {
        "command": " ".join(["python"] + sys.argv), "machine": _machine(), "num_steps": steps,
        "host_devices": ndev,
        "counting": "env steps = moves applied to live envs (reset-only steps excluded); "
                    "tictactoe = agent random-legal move + expert reply, both counted; library "
                    "envs (adapter vs the library's own step): N * steps, resets included",
        "library_envs": library_envs,
        "results": rows, "summary": summary,
    })
    print(f"wrote {args.out} (key 'envs')")


# ---------------------------------------------------------------------------- search
def bench_search(num_simulations: int, batch: int, reps: int, calls: int) -> dict[str, Any]:
    """Median root searches/s of the compiled search, Cartpole preset network, ``batch`` roots."""
    cfg = resolve(Config(env="cartpole"))
    env = make("cartpole")
    net = make_network(cfg, env.num_actions, env.observation_shape)
    search = make_search(
        net, num_simulations=num_simulations, discount=cfg.discount, two_player=False,
        dirichlet_alpha=cfg.dirichlet_alpha, dirichlet_fraction=cfg.dirichlet_fraction,
        pb_c_init=cfg.pb_c_init, pb_c_base=cfg.pb_c_base, qtransform=cfg.qtransform)
    k_net, k_env, k_search = jax.random.split(jax.random.PRNGKey(0), 3)
    params = net.init(k_net, jnp.zeros((1, *env.observation_shape), jnp.float32),
                      jnp.zeros((1,), jnp.int32))
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(k_env, batch))
    obs, legal = states.observation, states.legal_action_mask
    fn = jax.jit(lambda p, k, o, m: search(p, k, o, m, True))
    keys = jax.random.split(k_search, reps * calls + 1)
    t0 = time.perf_counter()
    compiled = fn.lower(params, keys[0], obs, legal).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(params, keys[0], obs, legal))  # warm-up
    times = []
    for r in range(reps):
        t0 = time.perf_counter()
        for c in range(calls):
            out = compiled(params, keys[1 + r * calls + c], obs, legal)
        jax.block_until_ready(out)
        times.append(time.perf_counter() - t0)
    median = statistics.median(times)
    return {"num_simulations": num_simulations, "batch": batch, "reps": reps, "calls": calls,
            "compile_s": compile_s, "median_rep_s": median, "ms_per_call": 1e3 * median / calls,
            "searches_per_s": batch * calls / median,
            "simulations_per_s": batch * calls * num_simulations / median}


def _search_table(rows: list[dict[str, Any]]) -> str:
    head = (f"{'sims':>5} {'B':>5} {'searches/s':>12} {'sims/s':>12} {'ms/call':>9} "
            f"{'compile s':>9}")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['num_simulations']:>5} {r['batch']:>5} {r['searches_per_s']:>12,.0f} "
                     f"{r['simulations_per_s']:>12,.0f} {r['ms_per_call']:>9.2f} "
                     f"{r['compile_s']:>9.2f}")
    return "\n".join(lines if rows else lines[:1])


def cmd_search(args: argparse.Namespace) -> None:
    sizes = _int_list(args.sizes) if args.sizes else ([1, 20] if args.quick else [1, 20, 256])
    sims = _int_list(args.sims)
    reps = args.reps or (3 if args.quick else 5)
    calls = args.calls or (5 if args.quick else 10)
    machine = _machine()
    rows = []
    print(_search_table([]).splitlines()[0])
    for n_sim in sims:
        for b in sizes:
            rows.append(bench_search(n_sim, b, reps, calls))
            print(_search_table(rows[-1:]).splitlines()[-1], flush=True)
    print()
    print(_search_table(rows))
    _merge_json(args.out, "search", {
        "command": " ".join(["python"] + sys.argv), "machine": machine,
        "loadavg_end_1_5_15": list(os.getloadavg()),
        "what": "jit(make_search(...)) with the Cartpole preset network (untrained weights), root "
                "noise on, full PolicyOutput returned; searches/s = roots searched per second",
        "results": rows,
    })
    print(f"wrote {args.out} (key 'search')")


# ---------------------------------------------------------------------------- train
def bench_train(game: str, variant: str, seeds: int, eval_every: int, calls: int,
                max_warmup_calls: int = 50, num_envs: int | None = None) -> dict[str, Any]:
    """Compile time and steady-state speed of ``jit(vmap(trainer.run))`` for one setting.

    ``num_envs`` (default: the preset's) sets the parallel self-play games per seed; the train
    steps per move follow it (``train_ratio * num_envs``), so the ratio stays the paper's."""
    cfg = resolve(Config(env=game, variant=variant, seeds=seeds, steps=10**6,
                         eval_every=eval_every, num_envs=num_envs,
                         **({"n": 6} if game == "minigrid" else {})))
    trainer = make_train(cfg)
    sharding = run_sharding(cfg, seeds)  # None unless --cpu-devices split the CPU (and S divides)
    state = jax.jit(jax.vmap(trainer.init), out_shardings=sharding)(seed_keys(cfg))
    t0 = time.perf_counter()
    run = per_entry(trainer.run, sharding, donate_argnums=0).lower(state).compile()
    compile_s = time.perf_counter() - t0
    warmup = 0
    while warmup < max_warmup_calls:  # until every seed trains (its buffer holds a game)
        state, _ = jax.block_until_ready(run(state))
        warmup += 1
        if int(jnp.min(state.train_step)) > 0:
            break
    times, train_steps, env_steps = [], [], []
    for _ in range(calls):
        ts0, es0 = np.asarray(state.train_step), np.asarray(state.env_steps)
        t0 = time.perf_counter()
        state, _ = jax.block_until_ready(run(state))
        times.append(time.perf_counter() - t0)
        train_steps.append(float(np.mean(np.asarray(state.train_step) - ts0)))  # per seed
        env_steps.append(float(np.sum(np.asarray(state.env_steps) - es0)))  # all seeds
    per_seed = statistics.median(t / w for t, w in zip(train_steps, times, strict=True))
    upm = round(cfg.train_ratio * cfg.num_envs)
    return {
        "game": game if game != "minigrid" else f"minigrid{cfg.n}", "env": game, "variant": variant,
        "seeds": seeds, "eval_every": eval_every, "moves_per_call": trainer.moves_per_call,
        "train_steps_per_call": trainer.moves_per_call * upm, "num_envs": cfg.num_envs,
        "num_simulations": cfg.num_simulations, "batch_size": cfg.batch_size,
        "devices": 1 if sharding is None else len(sharding.mesh.devices),
        "warmup_calls": warmup, "calls": calls, "compile_s": compile_s,
        "median_call_s": statistics.median(times),
        "train_steps_per_s_per_seed": per_seed,
        "train_steps_per_s_aggregate": seeds * per_seed,
        "env_steps_per_s_aggregate": statistics.median(
            e / w for e, w in zip(env_steps, times, strict=True)),
        "env_steps_per_s_per_seed": statistics.median(
            e / w for e, w in zip(env_steps, times, strict=True)) / seeds,
        "wall_s_per_1k_train_steps": 1000.0 / per_seed,
        "vs_muzero_general": (seeds * per_seed / MUZERO_GENERAL_TRAIN_STEPS_PER_S[game]
                              if game in MUZERO_GENERAL_TRAIN_STEPS_PER_S else None),
    }


def _train_table(rows: list[dict[str, Any]]) -> str:
    head = (f"{'game':<10} {'variant':<7} {'seeds':>5} {'envs':>4} {'steps/s/seed':>12} "
            f"{'steps/s agg':>11} "
            f"{'env st/s agg':>12} {'s/1k steps':>10} {'vs mzg':>7} {'compile s':>9}")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['game']:<10} {r['variant']:<7} {r['seeds']:>5} {r['num_envs']:>4} "
            f"{r['train_steps_per_s_per_seed']:>12.1f} {r['train_steps_per_s_aggregate']:>11.1f} "
            f"{r['env_steps_per_s_aggregate']:>12.1f} {r['wall_s_per_1k_train_steps']:>10.2f} "
            f"{r['vs_muzero_general']:>6.2f}x {r['compile_s']:>9.1f}")
    return "\n".join(lines if rows else lines[:1])


def cmd_train(args: argparse.Namespace) -> None:
    if args.cpu_devices > 1:  # before JAX starts: single-threaded CPU devices, as run.py's auto
        configure_cpu_devices(args.cpu_devices, [args.cpu_devices])
    games = args.games.split(",") if args.games else (
        ["cartpole"] if args.quick else ["cartpole", "minigrid", "tictactoe"])
    variants = args.variants.split(",")
    seeds_list = _int_list(args.seeds) if args.seeds else ([1, 4] if args.quick else [1, 4, 10, 32])
    eval_every = args.eval_every or (60 if args.quick else 300)
    calls = args.calls or (3 if args.quick else 5)
    from offzero.config import ConfigError, check_env_name

    for g in games:  # the paper's games, or library envs (pgx:connect_four, ...)
        try:
            check_env_name(g)
        except ConfigError as err:
            raise SystemExit(f"error: {err}") from None
    machine = _machine()
    rows, rss, summary = [], {}, {}
    print(_train_table([]).splitlines()[0])
    envs_list = _int_list(args.num_envs) if args.num_envs else [None]
    for game in games:
        for variant in variants:
            for seeds in seeds_list:
                for num_envs in envs_list:
                    rows.append(bench_train(game, variant, seeds, eval_every, calls,
                                            num_envs=num_envs))
                    print(_train_table(rows[-1:]).splitlines()[-1], flush=True)
            preset_envs = resolve(Config(env=game)).num_envs
            by_seeds = {r["seeds"]: r for r in rows if r["env"] == game
                        and r["variant"] == variant and r["num_envs"] == preset_envs}
            one, ten = by_seeds.get(1), by_seeds.get(10)
            summary[f"{rows[-1]['game']} {variant}"] = {
                "vs_muzero_general": ten["vs_muzero_general"] if ten else None,
                "seeds_cost_ratio": (ten["wall_s_per_1k_train_steps"]
                                     / one["wall_s_per_1k_train_steps"]) if one and ten else None,
                # the same ratio for every measured seed count (s/1k steps at S / at 1 seed)
                "seeds_cost_ratio_by_seeds": {
                    s: r["wall_s_per_1k_train_steps"] / one["wall_s_per_1k_train_steps"]
                    for s, r in sorted(by_seeds.items())} if one else None,
            }
        rss[game] = _peak_rss_mb()
        print(f"peak RSS after {game}: {rss[game]:,.0f} MB (cumulative peak of the process)",
              flush=True)
    print()
    print(_train_table(rows))
    print()
    for k, v in summary.items():
        vs = "n/a (no 10-seed run)" if v["vs_muzero_general"] is None else f"{v['vs_muzero_general']:.2f}x"
        cost = ("n/a (needs seeds 1 and 10)" if v["seeds_cost_ratio"] is None
                else f"{v['seeds_cost_ratio']:.2f}")
        by = v["seeds_cost_ratio_by_seeds"]
        every = "" if not by else " [" + ", ".join(f"{s}: {c:.2f}" for s, c in by.items()) + "]"
        print(f"{k}: vs muzero-general (10 seeds, aggregate) {vs}; "
              f"seeds_cost_ratio (s/1k steps, 10 vs 1 seed) {cost}{every}")
    print(MUZERO_GENERAL_NOTE)
    _merge_json(args.out, "train" if args.cpu_devices <= 1 else f"train_cpu_devices_{args.cpu_devices}", {
        "command": " ".join(["python"] + sys.argv), "machine": machine,
        "loadavg_end_1_5_15": list(os.getloadavg()),
        "what": "jit(vmap(trainer.run), donate_argnums=0) (with --cpu-devices N > 1: N "
                "single-threaded CPU devices, each running its block of seeds via shard_map, "
                "where the seeds divide by N); steps=10**6; train/env steps are "
                "counter increments over timed calls after warm-up; aggregate = all seeds",
        "cpu_devices": args.cpu_devices,
        "muzero_general_train_steps_per_s": MUZERO_GENERAL_TRAIN_STEPS_PER_S,
        "muzero_general_note": MUZERO_GENERAL_NOTE,
        "peak_rss_mb_after_game": rss, "results": rows, "summary": summary,
    })
    print(f"wrote {args.out} (key 'train')")


# ---------------------------------------------------------------------------- run
RUN_PY = os.path.join(os.path.dirname(os.path.abspath(__file__)), "run.py")
# muzero-general on this machine (paper settings, one run): seconds from start to its first
# train step, and its memory (all its processes together).
MUZERO_GENERAL_FIRST_STEP_S = 21.0
MUZERO_GENERAL_MEMORY_MB = 3500.0


def bench_run(game: str, seeds: int, steps: int | None, extra: list[str],
              stop_at_first_step: bool = False) -> dict[str, Any]:
    """``run.py env=game seeds=S steps=...`` as a user runs it, in a fresh process (cold
    compilation cache): seconds from process start to the "compiled" line and to the first
    progress line showing a train step (an upper bound: the line comes at the end of the first
    compiled call), total wall time, and the child's peak RSS (``ru_maxrss`` of the waited-for
    process). ``steps=None``: the
    paper's; ``stop_at_first_step``: the child is stopped after the first train step (for the
    start-up time of a full-length run, whose first call is as long as the paper's schedule
    makes it)."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, RUN_PY, f"env={game}", f"seeds={seeds}",
               *([f"steps={steps}"] if steps else []), f"out={os.path.join(tmp, 'run')}", *extra]
        env = dict(os.environ, OFFZERO_COMPILE_CACHE="off")  # no warm cache from earlier runs
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                env=env)
        first_step_s, compiled_s, lines = None, None, []
        for line in proc.stdout:
            lines.append(line)
            if compiled_s is None and "] compiled in " in line:
                compiled_s = time.perf_counter() - t0
            if first_step_s is None and "train_step=" in line and not line.split(
                    "train_step=")[1].startswith("0/"):
                first_step_s = time.perf_counter() - t0
                if stop_at_first_step:
                    proc.kill()
                    break
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        if status != 0 and not stop_at_first_step:
            raise SystemExit(f"{' '.join(cmd)} failed:\n{''.join(lines[-20:])}")
    peak_mb = usage.ru_maxrss / 1024
    return {"game": game, "seeds": seeds, "steps": steps, "extra": extra,
            "stopped_at_first_step": stop_at_first_step,
            "command": " ".join(["python", "experiments/run.py"] + cmd[2:-1 - len(extra)] + extra),
            "first_train_step_s": first_step_s, "compiled_s": compiled_s,
            "wall_s": wall, "peak_rss_mb": peak_mb,
            "first_step_vs_muzero_general": first_step_s / MUZERO_GENERAL_FIRST_STEP_S,
            "memory_vs_muzero_general": peak_mb / MUZERO_GENERAL_MEMORY_MB}


def cmd_run(args: argparse.Namespace) -> None:
    games = args.games.split(",") if args.games else (
        ["minigrid"] if args.quick else ["cartpole", "minigrid", "tictactoe"])
    steps = args.steps or (100 if args.quick else 200)
    reps = args.reps or (1 if args.quick else 3)
    rows = []
    head = (f"{'game':<16} {'seeds':>5} {'steps':>6} {'compiled s':>10} {'1st call s':>10} "
            f"{'wall s':>8} {'peak RSS MB':>11}")
    print(head + "\n" + "-" * len(head), flush=True)
    for game in games:
        for variant in args.variants.split(","):
            extra = [f"variant={variant}"] + (["n=6"] if game == "minigrid" else [])
            # start-up of the paper's full-length run (stopped there), then a short whole run;
            # each repeated in fresh processes, medians reported, every repetition kept
            starts, shorts = [], []
            for _ in range(reps):
                starts.append(bench_run(game, args.seeds, None, extra, stop_at_first_step=True))
                shorts.append(bench_run(game, args.seeds, steps, extra))
            r = dict(shorts[0], reps=reps)
            for key, source in (("compiled_s", starts), ("first_train_step_s", starts),
                                ("wall_s", shorts), ("peak_rss_mb", shorts)):
                r[key + "_reps"] = [x[key] for x in source]
                r[key] = statistics.median(r[key + "_reps"])
            r["first_train_step_s_short_run"] = statistics.median(
                x["first_train_step_s"] for x in shorts)
            r["first_step_vs_muzero_general"] = r["first_train_step_s"] / MUZERO_GENERAL_FIRST_STEP_S
            r["memory_vs_muzero_general"] = r["peak_rss_mb"] / MUZERO_GENERAL_MEMORY_MB
            rows.append(r)
            print(f"{game + ' ' + variant:<16} {r['seeds']:>5} {steps:>6} {r['compiled_s']:>10.1f} "
                  f"{r['first_train_step_s']:>10.1f} {r['wall_s']:>8.1f} "
                  f"{r['peak_rss_mb']:>11,.0f}", flush=True)
    print(f"muzero-general on this machine: first train step after {MUZERO_GENERAL_FIRST_STEP_S:.0f} s,"
          f" ~{MUZERO_GENERAL_MEMORY_MB:,.0f} MB")
    _merge_json(args.out, "run", {
        "command": " ".join(["python"] + sys.argv), "machine": _machine(),
        "what": "experiments/run.py in fresh processes, medians over `reps` repetitions (each "
                "kept in *_reps): time to the 'compiled' line and to the first progress line "
                "with a train step > 0 (upper bound) of the paper's full-length run (stopped "
                "there); wall and peak RSS of a whole run of `steps` train steps",
        "muzero_general_first_step_s": MUZERO_GENERAL_FIRST_STEP_S,
        "muzero_general_memory_mb": MUZERO_GENERAL_MEMORY_MB, "results": rows,
    })
    print(f"wrote {args.out} (key 'run')")


def cmd_pool(args: argparse.Namespace) -> None:
    """Pools the ``train`` sections of several bench JSON files (repetitions made in separate
    processes, e.g. 1 seed on XLA's device and 10 seeds on single-threaded devices): the median
    train steps/s per seed of each (game, variant, seeds) over every repetition, and from those
    the 10-vs-1-seed cost ratio and the 10-seed aggregate against muzero-general."""
    reps: dict[tuple[str, str, int], list[float]] = {}
    for path in args.files:
        with open(path) as f:
            data = json.load(f)
        for key, section in data.items():
            if not key.startswith("train"):
                continue
            for r in section["results"]:
                reps.setdefault((r["game"], r["variant"], r["seeds"]), []).append(
                    r["train_steps_per_s_per_seed"])
    rows = []
    for game, variant in sorted({(g, v) for g, v, _ in reps}):
        one, ten = reps.get((game, variant, 1)), reps.get((game, variant, 10))
        if not one or not ten:
            continue
        m1, m10 = statistics.median(one), statistics.median(ten)
        env = "minigrid" if game.startswith("minigrid") else game
        rows.append({
            "game": game, "variant": variant, "one_seed_reps": one, "ten_seeds_reps": ten,
            "one_seed_median": m1, "ten_seeds_median_per_seed": m10,
            "ten_seeds_aggregate": 10 * m10, "seeds_cost_ratio": m1 / m10,
            "seeds_cost_ratio_range": [min(one) / max(ten), max(one) / min(ten)],
            "vs_muzero_general": (10 * m10 / MUZERO_GENERAL_TRAIN_STEPS_PER_S[env]
                                  if env in MUZERO_GENERAL_TRAIN_STEPS_PER_S else None),
        })
        r = rows[-1]
        print(f"{game:<10} {variant:<7} 1 seed {m1:7.1f} steps/s ({len(one)} reps)  10 seeds "
              f"{10 * m10:7.1f} aggregate ({len(ten)} reps)  10-vs-1 cost {r['seeds_cost_ratio']:.2f} "
              f"(reps {r['seeds_cost_ratio_range'][0]:.2f}-{r['seeds_cost_ratio_range'][1]:.2f})  "
              + (f"{r['vs_muzero_general']:.0f}x muzero-general" if r["vs_muzero_general"] else ""))
    _merge_json(args.out, "pool", {"command": " ".join(["python"] + sys.argv),
                                   "files": args.files, "rows": rows})
    print(f"wrote {args.out} (key 'pool')")


def _int_list(text: str) -> list[int]:
    return [int(x) for x in text.split(",") if x.strip()]


def cmd_all(args: argparse.Namespace) -> None:
    """Each section in a fresh process: ``envs`` sets the number of XLA host devices, which
    must not leak into the others, and each section's peak RSS is its own."""
    common = (["--quick"] if args.quick else []) + ["--out", args.out]
    for name in ("envs", "search", "train", "run"):
        print(f"\n===== {name} =====", flush=True)
        subprocess.run([sys.executable, __file__, name] + common, check=True)


SUBCOMMANDS: dict[str, Callable[[argparse.Namespace], None]] = {
    "envs": cmd_envs, "search": cmd_search, "train": cmd_train, "run": cmd_run, "all": cmd_all,
    "pool": cmd_pool,
}


def main(argv: list[str] | None = None) -> None:
    args = _parser().parse_args(argv)
    SUBCOMMANDS[args.command](args)


if __name__ == "__main__":
    main()
