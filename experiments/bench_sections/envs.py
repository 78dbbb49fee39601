"""``envs``: env steps per second of the JAX envs under ``jit(vmap(...))`` + ``lax.scan`` with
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
"N devices": the same program with the env axis split over ``envs_host_devices`` XLA CPU
devices (default one per core, via ``jax_num_cpu_devices``); jit partitions it, results are
bit-identical, and each device runs its half on its own core. Gymnasium's numpy env uses one
core, so these rows compare the whole machine against gymnasium; the 1-device rows compare
one stream of kernels against it.

Times are medians over ``envs_reps`` repetitions after a warm-up run; compile time
(``.lower().compile()``) is reported apart and excluded.

Library envs (``envs_library``, default every one whose library is installed of
pgx:tic_tac_toe, pgx:connect_four, gymnax:CartPole-v1, navix:Navix-Empty-5x5-v0): two rows per
env and size in the same process, the same program shape for both: ``jit`` of a ``lax.scan``
over ``envs_steps`` steps of ``vmap`` over N envs, actions uniformly random among the legal ones
(pre-drawn uniforms), each side resetting finished episodes its own way: "offzero adapter" =
``AutoReset(adapter).step`` (a reset from a fresh key selected where the state was finished),
"<library> own step" = the library's stepping as its docs use it: pgx's ``step`` wrapped in
``pgx.experimental.auto_reset``, gymnax's ``env.step`` and navix's ``env.step`` (both reset by
themselves). Counting there: every env of every scan step (``N * steps``), resets included, for
both rows alike; ``vs_library`` in the summary is the adapter's rate over the library's.

Quick: 64 envs only, 64 steps, 2 repetitions; Cartpole with the env axis last on one device and
on every device, MiniGrid and TicTacToe on one device, gymnasium, the library envs.
"""

from __future__ import annotations

import functools
import os
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from bench_sections.common import CommonKeys, command_line, int_list, machine, merge_json, table
from offzero.config import key

ABOUT = "env steps/s: JAX envs vs gymnasium's vectorised CartPole, library envs vs their own step"
REFRESH_EVERY = 8  # steps per block sharing one draw of start states ("pool" resets)
LIBRARY_ENVS = ("pgx:tic_tac_toe", "pgx:connect_four", "gymnax:CartPole-v1",
                "navix:Navix-Empty-5x5-v0")
_OWN_RESET = {"pgx": "pgx.experimental.auto_reset", "gymnax": "env.step auto-resets",
              "navix": "env.step auto-resets"}


@dataclass(frozen=True)
class Keys:
    """The envs section's keys."""

    envs_sizes: str = key("", "parallel envs N, comma list (unset: 1,64,1024,8192; quick 64)",
                          group="envs", units="envs")
    envs_steps: int | None = key(None, "scan steps per repetition (unset: 1000; quick 64)",
                                 group="envs", ge=1, units="steps")
    envs_reps: int | None = key(None, "timed repetitions, median (unset: 3; quick 2)",
                                group="envs", ge=1)
    envs_library: str = key("", "comma list of library envs timed against their library's own "
                            "step, or none (unset: those of pgx:tic_tac_toe, pgx:connect_four, "
                            "gymnax:CartPole-v1, navix:Navix-Empty-5x5-v0 whose library is "
                            "installed)", group="envs")
    envs_skip_native: bool = key(False, "only the library-env rows (not offzero's own envs nor "
                                 "gymnasium)", group="envs")
    envs_host_devices: int | None = key(None, "XLA CPU devices to split the env axis over "
                                        "(unset: one per core; 1 = single-device rows only)",
                                        group="envs", ge=1, units="devices")


def check(keys: Keys) -> None:
    """A bad value of a key, before JAX loads (a :class:`ConfigError`)."""
    if keys.envs_sizes:
        int_list(keys.envs_sizes, "envs_sizes")


def _pick_legal(mask, u16, axis: int):
    """The ``floor(u * count)``-th legal action, u = ``u16 / 2**16``, per env: ``[N]``.

    ``mask`` is ``[N, A]`` (``axis = 0``) or ``[A, N]`` (``axis = -1``); ``u16`` is ``[N]``.
    Exactly uniform for 2 legal actions, within 1e-4 of uniform for up to 9.
    """
    import jax.numpy as jnp

    a_axis = 1 if axis == 0 else 0
    count = jnp.sum(mask, axis=a_axis, dtype=jnp.int32)
    k = jnp.expand_dims((u16.astype(jnp.int32) * count) >> 16, a_axis)
    first = jnp.cumsum(mask, axis=a_axis, dtype=jnp.int32) > k
    return jnp.argmax(first, axis=a_axis).astype(jnp.int32)


def _where_env(cond, a: Any, b: Any, axis: int) -> Any:
    """Leaf-wise ``where(cond, a, b)`` for batched trees, ``cond`` ``[N]`` on batch ``axis``."""
    import jax
    import jax.numpy as jnp

    def pick(x, y):
        shape = (-1,) + (1,) * (x.ndim - 1) if axis == 0 else (1,) * (x.ndim - 1) + (-1,)
        return jnp.where(cond.reshape(shape), x, y)

    return jax.tree.map(pick, a, b)


def _jax_program(name: str, num_envs: int, reset_mode: str, axis: int) -> tuple[Callable, Any]:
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
    import jax
    import jax.numpy as jnp

    from offzero.envs import AutoReset, expert, make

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


def _env_sharding(num_devices: int, axis: int, ndim: int):
    """Splits the env axis (``axis`` 0 or -1 of an ``ndim``-d leaf) over ``num_devices``."""
    import jax
    import numpy as np

    mesh = jax.sharding.Mesh(np.asarray(jax.devices()[:num_devices]), ("env",))
    spec = [None] * ndim
    spec[axis] = "env"
    return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec(*spec))


def _draws(num_steps: int, num_envs: int, count: int) -> list:
    """``count`` pre-drawn ``[num_steps, num_envs]`` arrays of uint16 action numbers."""
    import jax.numpy as jnp
    import numpy as np

    rng = np.random.default_rng(0)
    return [jnp.asarray(rng.integers(0, 2**16, (num_steps, num_envs), dtype=np.uint16))
            for _ in range(count)]


def _compiled(run: Callable, *args) -> tuple[Callable, float]:
    """``(run compiled for args, compile seconds)``."""
    t0 = time.perf_counter()
    compiled = run.lower(*args).compile()
    return compiled, time.perf_counter() - t0


def bench_jax(name: str, num_envs: int, num_steps: int, reps: int,
              reset_mode: str = "pool", axis: int = 0, devices: int = 1) -> dict[str, Any]:
    """Median env steps/s of ``name`` over ``reps`` runs of ``num_steps`` scan steps.

    ``devices > 1``: the same program with the env axis of the states and of the pre-drawn
    action numbers split over that many (host) devices; jit partitions it (the envs never
    interact, only the two step counters are summed across devices). Bit-identical results.
    """
    import jax

    num_steps = -(-num_steps // REFRESH_EVERY) * REFRESH_EVERY  # whole blocks
    run, states = _jax_program(name, num_envs, reset_mode, axis)
    # Pre-drawn random numbers for the agent's actions, as gymnasium gets pre-drawn actions.
    draws = _draws(num_steps, num_envs, reps + 1)
    if devices > 1:
        states = jax.tree.map(
            lambda x: jax.device_put(x, _env_sharding(devices, axis, x.ndim)), states)
        draws = [jax.device_put(d, _env_sharding(devices, -1, 2)) for d in draws]
    key = jax.random.PRNGKey(1)
    compiled, compile_s = _compiled(run, states, draws[0], key)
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
    import numpy as np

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
    import jax
    import jax.numpy as jnp

    from offzero.envs import AutoReset, make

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
    import jax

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
    import jax

    _, our_init, our_step, their_init, their_step = _library_steps(env_id)
    lib = env_id.split(":")[0]
    draws = _draws(num_steps, num_envs, reps + 1)
    rows = []
    for impl, init, step in (("offzero adapter (AutoReset)", our_init, our_step),
                             (f"{lib} own step ({_OWN_RESET[lib]})", their_init, their_step)):
        run, states = _scan_program(init, step, num_envs)
        key = jax.random.PRNGKey(1)
        compiled, compile_s = _compiled(run, states, draws[0], key)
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


def _library_env_list(text: str) -> list[str]:
    from offzero.envs.adapters import installed

    if not text:
        return [e for e in LIBRARY_ENVS if installed(e.split(":")[0])]
    return [] if text == "none" else [e for e in text.split(",") if e]


def _summary(rows: list[dict], sizes: list[int], library_envs: list[str]) -> dict[str, float]:
    """Each JAX Cartpole row over gymnasium's, and each adapter over its library, per N."""
    rate = {(r["impl"], r["env"], r["num_envs"]): r["steps_per_s"] for r in rows}
    gym_impl = next((r["impl"] for r in rows if r["impl"].startswith("gymnasium")), None)
    summary = {}
    for n in sizes:
        for impl in sorted({r["impl"] for r in rows if r["impl"].startswith("jax")}):
            if (impl, "cartpole", n) in rate and (gym_impl, "cartpole", n) in rate:
                summary[f"cartpole {impl} / gymnasium, N={n}"] = (
                    rate[(impl, "cartpole", n)] / rate[(gym_impl, "cartpole", n)])
        for env_id in library_envs:
            ours, theirs = [r["steps_per_s"] for r in rows
                            if r["env"] == env_id and r["num_envs"] == n]
            summary[f"{env_id} offzero adapter / {env_id.split(':')[0]} own step, N={n}"] = (
                ours / theirs)
    return summary


def main(keys: Keys, common: CommonKeys) -> int:
    import jax

    from offzero.cli import enable_compile_cache

    # Before JAX creates its CPU backend: one XLA host device per core, so that the env axis
    # can be split over the cores (one device = one stream of kernels).
    jax.config.update("jax_num_cpu_devices", keys.envs_host_devices or os.cpu_count() or 1)
    enable_compile_cache(common.compile_cache)
    ndev = len(jax.devices())
    sizes = (int_list(keys.envs_sizes, "envs_sizes") if keys.envs_sizes
             else [64] if common.quick else [1, 64, 1024, 8192])
    steps = keys.envs_steps or (64 if common.quick else 1000)
    reps = keys.envs_reps or (2 if common.quick else 3)
    # (env, reset mode, env axis, devices); env axis last only helps Cartpole (measured).
    cases = [("cartpole", "pool", -1, 1), ("cartpole", "pool", 0, 1), ("cartpole", "key", 0, 1),
             ("minigrid", "pool", 0, 1), ("tictactoe", "pool", 0, 1)]
    if ndev > 1:
        cases += [("cartpole", "pool", -1, ndev), ("minigrid", "pool", 0, ndev),
                  ("tictactoe", "pool", 0, ndev)]
    if common.quick:  # one program per env (and Cartpole's on every device), each compile ~1-4 s
        cases = [c for c in cases if c[2] == -1 or (c[0] != "cartpole" and c[3] == 1)]
    library_envs = _library_env_list(keys.envs_library)
    if keys.envs_skip_native:
        cases = []
    rows = []

    def add(*new: dict) -> None:  # each row printed as it is measured
        rows.extend(new)
        print("\n".join(table([r]).splitlines()[-1] for r in new), flush=True)

    print(table([]))
    for n in sizes:
        for name, reset_mode, axis, devices in cases:
            if n % devices == 0:
                add(bench_jax(name, n, steps, reps, reset_mode, axis, devices))
        if not keys.envs_skip_native:
            add(bench_gymnasium(n, steps, reps))
        for env_id in library_envs:
            add(*bench_library(env_id, n, steps, reps))
    print()
    print(table(rows))
    summary = _summary(rows, sizes, library_envs)
    print("\n" + "\n".join(f"{k}: {v:.2f}x" for k, v in summary.items()))
    merge_json(common.out, "envs", {
        "command": command_line(), "machine": machine(), "num_steps": steps,
        "host_devices": ndev,
        "counting": "env steps = moves applied to live envs (reset-only steps excluded); "
                    "tictactoe = agent random-legal move + expert reply, both counted; library "
                    "envs (adapter vs the library's own step): N * steps, resets included",
        "library_envs": library_envs,
        "results": rows, "summary": summary,
    })
    return 0
