"""``search``: root searches per second of the compiled search (``jit`` of ``make_search(...)``,
root noise on, the whole ``PolicyOutput`` incl. the tree returned) with the Cartpole preset's
network (freshly initialised weights) at 5, 25 and 50 simulations over ``B`` roots (Cartpole
start states). One repetition = ``search_calls`` back-to-back calls with fresh keys; searches/s
= ``B * calls / time``, median over ``search_reps`` repetitions after one warm-up call.

Quick: 5 simulations over 20 roots, 3 repetitions of 5 calls.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass
from typing import Any

from bench_sections.common import CommonKeys, command_line, int_list, loadavg, machine, merge_json
from offzero.config import key

ABOUT = "searches/s of the compiled search at 5/25/50 simulations"


@dataclass(frozen=True)
class Keys:
    """The search section's keys."""

    search_sizes: str = key("", "roots per call B, comma list (unset: 1,20,256; quick 20)",
                            group="search", units="roots")
    search_sims: str = key("", "simulations, comma list (unset: 5,25,50; quick 5)",
                           group="search", units="simulations")
    search_reps: int | None = key(None, "timed repetitions, median (unset: 5; quick 3)",
                                  group="search", ge=1)
    search_calls: int | None = key(None, "calls per repetition (unset: 10; quick 5)",
                                   group="search", ge=1)


def check(keys: Keys) -> None:
    for name in ("search_sizes", "search_sims"):
        if getattr(keys, name):
            int_list(getattr(keys, name), name)


def bench_search(num_simulations: int, batch: int, reps: int, calls: int) -> dict[str, Any]:
    """Median root searches/s of the compiled search, Cartpole preset network, ``batch`` roots."""
    import jax
    import jax.numpy as jnp

    from offzero.config import Config, resolve
    from offzero.envs import make
    from offzero.search import make_search
    from offzero.train import make_network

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


def main(keys: Keys, common: CommonKeys) -> int:
    from offzero.cli import enable_compile_cache

    enable_compile_cache(common.compile_cache)
    sizes = (int_list(keys.search_sizes, "search_sizes") if keys.search_sizes
             else [20] if common.quick else [1, 20, 256])
    sims = (int_list(keys.search_sims, "search_sims") if keys.search_sims
            else [5] if common.quick else [5, 25, 50])
    reps = keys.search_reps or (3 if common.quick else 5)
    calls = keys.search_calls or (5 if common.quick else 10)
    info = machine()
    rows = []
    print(_search_table([]).splitlines()[0])
    for n_sim in sims:
        for b in sizes:
            rows.append(bench_search(n_sim, b, reps, calls))
            print(_search_table(rows[-1:]).splitlines()[-1], flush=True)
    print()
    print(_search_table(rows))
    merge_json(common.out, "search", {
        "command": command_line(), "machine": info, "loadavg_end_1_5_15": loadavg(),
        "what": "jit(make_search(...)) with the Cartpole preset network (untrained weights), root "
                "noise on, full PolicyOutput returned; searches/s = roots searched per second",
        "results": rows,
    })
    return 0
