"""``check_env``: a conformance check of the offzero env contract, run over every env.

It plays random legal moves (with auto-reset, so several episodes are covered) and checks:
field shapes and dtypes; state structure preserved by ``step`` (so ``lax.scan`` works); jit equals
no-jit; vmap equals a Python loop; finished states are absorbing (unchanged, reward 0); the legal
mask agrees with ``step`` (legal moves never set ``illegal_action``, an illegal one is a detectable
terminal no-op); step counting and truncation; determinism given the key; and that a jitted step
is traced once across calls with new values. Failures raise ``AssertionError`` with a message.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from offzero.envs.core import AutoReset, Env, State

_FIELDS = {
    "reward": ((), jnp.float32),
    "terminated": ((), jnp.bool_),
    "truncated": ((), jnp.bool_),
    "current_player": ((), jnp.int32),
    "step_count": ((), jnp.int32),
    "illegal_action": ((), jnp.bool_),
}


def _expect(ok: object, env: Env, message: str) -> None:
    if not bool(ok):
        raise AssertionError(f"check_env({env.name}): {message}")


def _same(env: Env, a: object, b: object, what: str, atol: float = 0.0) -> None:
    """Pytrees ``a`` and ``b`` are equal (floats to ``atol``); AssertionError naming the leaf."""
    la, ta = jax.tree_util.tree_flatten_with_path(a)
    lb, tb = jax.tree_util.tree_flatten_with_path(b)
    _expect(ta == tb, env, f"{what}: pytree structures differ ({ta} vs {tb})")
    for (path, x), (_, y) in zip(la, lb, strict=True):
        x, y = np.asarray(x), np.asarray(y)
        name = jax.tree_util.keystr(path)
        _expect(x.shape == y.shape, env, f"{what}: {name} shapes {x.shape} vs {y.shape}")
        if atol and np.issubdtype(x.dtype, np.floating):
            ok = np.allclose(x, y, rtol=0.0, atol=atol)
        else:
            ok = np.array_equal(x, y)
        _expect(ok, env, f"{what}: {name} differs, {x.ravel()[:8]} vs {y.ravel()[:8]}")


def _check_fields(env: Env, state: State, batch_shape: tuple[int, ...], where: str) -> None:
    def check(name: str, value: object, shape: tuple[int, ...], dtype: object) -> None:
        got_shape, got_dtype, dtype = tuple(jnp.shape(value)), jnp.result_type(value), np.dtype(dtype)
        want = batch_shape + tuple(shape)
        _expect(got_shape == want, env, f"{where}: {name} has shape {got_shape}, expected {want}")
        _expect(got_dtype == dtype, env, f"{where}: {name} has dtype {got_dtype}, expected {dtype}")

    check("observation", state.observation, tuple(env.observation_shape), jnp.float32)
    check("legal_action_mask", state.legal_action_mask, (env.num_actions,), jnp.bool_)
    for name, (shape, dtype) in _FIELDS.items():
        check(name, getattr(state, name), shape, dtype)


def _rollout(env: Env, key: jax.Array, num_steps: int) -> tuple[State, jax.Array, State]:
    """Random legal play with auto-reset. Returns (states ``[T]``, actions ``[T]``, next ``[T]``).

    ``next[t] = AutoReset(env).step(states[t], actions[t], key_t)``. Random numbers are drawn
    outside the scan (one uniform per step picks the legal action), which keeps compiles short.
    """
    auto = AutoReset(env)
    reset_key, act_key, key = jax.random.split(key, 3)
    uniforms = jax.random.uniform(act_key, (num_steps,))

    def body(state: State, xs: tuple[jax.Array, jax.Array]):
        u, key_t = xs
        mask = state.legal_action_mask
        k = jnp.minimum(jnp.floor(u * jnp.sum(mask)), jnp.sum(mask) - 1).astype(jnp.int32)
        action = jnp.argmax(jnp.cumsum(mask, dtype=jnp.int32) > k).astype(jnp.int32)
        nxt = auto.step(state, action, key_t)
        return nxt, (state, action, nxt)

    xs = (uniforms, jax.random.split(key, num_steps))
    _, out = jax.lax.scan(body, env.reset(reset_key), xs)
    return out


def _index(tree: object, *idx: int) -> object:
    """``tree[idx]`` leaf-wise (basic indexing)."""
    return jax.tree.map(lambda x: x[idx], tree)


def _take(tree: object, rows: np.ndarray) -> object:
    """Rows ``rows`` of the leading axis of every leaf."""
    return jax.tree.map(lambda x: x[rows], tree)


def _avals(tree: object) -> object:
    return jax.tree.map(lambda x: (x.shape, str(x.dtype), bool(getattr(x, "weak_type", False))),
                        jax.eval_shape(lambda t: t, tree))


def check_env(
    env: Env,
    key: jax.Array | None = None,
    num_steps: int | None = None,
    batch: int = 4,
    nojit_steps: int = 2,
) -> None:
    """Checks that ``env`` follows the offzero env contract (see module docstring).

    Args:
      env: the environment.
      key: PRNG key for the random play (default ``PRNGKey(0)``).
      num_steps: steps per rollout (default ``max(64, 4 * max_episode_steps)``, so every
        rollout contains finished states, by truncation at worst).
      batch: number of parallel rollouts.
      nojit_steps: steps re-run op by op under ``jax.disable_jit`` and compared with jit.

    ``env.stochastic_reset`` (if present) says whether resets from different keys must differ
    (True) or be identical (False); without it the different-keys check is skipped.

    Raises:
      AssertionError: naming the env and the failed property.
    """
    key = jax.random.PRNGKey(0) if key is None else key
    num_steps = max(64, 4 * env.max_episode_steps) if num_steps is None else num_steps
    keys = jax.random.split(key, batch)

    # Static attributes.
    _expect(isinstance(env.num_actions, int) and env.num_actions >= 1, env, "bad num_actions")
    _expect(isinstance(env.num_players, int) and env.num_players >= 1, env, "bad num_players")
    _expect(isinstance(env.max_episode_steps, int) and env.max_episode_steps >= 1, env,
            "bad max_episode_steps")

    # One compilation each, reused below. ``step`` counts its traces (checked at the end).
    traces = []

    def counted(state: State, action: jax.Array) -> State:
        traces.append(None)
        return env.step(state, action)

    reset = jax.jit(env.reset)
    step = jax.jit(counted)
    vstep = jax.jit(jax.vmap(env.step))
    batched = jax.jit(jax.vmap(_rollout, in_axes=(None, 0, None)), static_argnums=(0, 2))

    # Shapes, dtypes, and structure preserved by step (``eval_shape`` compares avals).
    first = reset(keys[0])
    _check_fields(env, first, (), "reset")
    after = jax.eval_shape(env.step, first, jnp.zeros((), jnp.int32))
    _expect(_avals(first) == _avals(after), env,
            f"step changes the state's shapes/dtypes/weak types:\n{_avals(first)}\n{_avals(after)}")
    _expect(not bool(first.done), env, "reset state is already finished")
    _expect(not bool(first.illegal_action), env, "reset state has illegal_action set")
    _expect(int(first.step_count) == 0, env, "reset state has step_count != 0")

    # vmap equals a Python loop, for resets.
    vreset = jax.jit(jax.vmap(env.reset))(keys)
    for b in range(batch):
        _same(env, reset(keys[b]), _index(vreset, b), f"vmap vs Python loop (reset {b})",
              atol=1e-6)

    # Different keys: resets differ iff the env says it is stochastic.
    stochastic = getattr(env, "stochastic_reset", None)
    if stochastic is not None:
        obs = np.asarray(jax.device_get(vreset.observation))
        differ = any(not np.array_equal(obs[0], obs[i]) for i in range(1, batch))
        _expect(differ == bool(stochastic), env,
                f"stochastic_reset={stochastic} but resets from different keys "
                f"{'differ' if differ else 'are identical'}")

    # Random legal play, ``batch`` rollouts of ``num_steps``; the same key replays it exactly.
    states, actions, nexts = jax.device_get(batched(env, keys, num_steps))
    _check_fields(env, states, (batch, num_steps), "rollout")
    _same(env, (states, actions), jax.device_get(batched(env, keys, num_steps)[:2]),
          "same key gave a different trajectory")

    # Flattened over batch and time; host (numpy) copies keep the bookkeeping off the compiler.
    flat = lambda tree: jax.tree.map(lambda x: np.asarray(x).reshape((-1,) + x.shape[2:]), tree)
    s, a, n = flat(states), flat(actions), flat(nexts)
    raw = jax.device_get(vstep(s, a))  # the env's own step, without auto-reset

    # vmap equals a Python loop of single steps, on rows spread over the play.
    for i in np.linspace(0, len(a) - 1, num=min(len(a), 3 * batch)).astype(int):
        _same(env, step(_index(s, i), a[i]), _index(raw, i), f"vmap vs Python loop (row {i})",
              atol=1e-5)

    # jit equals no-jit (op by op) along the first rollout.
    for t in range(min(nojit_steps, num_steps)):
        state, action = _index(states, 0, t), actions[0, t]
        with jax.disable_jit():
            eager = env.step(state, action)
        _same(env, step(state, action), eager, f"jit vs no-jit at step {t}", atol=1e-6)

    # Rules: legality, players, step counting and truncation, auto-reset.
    done = np.asarray(s.terminated) | np.asarray(s.truncated)
    live = ~done
    _expect(done.any(), env, f"no episode finished within {num_steps} steps")
    _expect(not s.illegal_action.any(), env, "random legal play set illegal_action")
    _expect(not raw.illegal_action.any(), env, "a legal action set illegal_action")
    _expect(s.legal_action_mask[live].any(axis=-1).all(), env, "a live state has no legal action")
    _expect(((s.current_player >= 0) & (s.current_player < env.num_players)).all(), env,
            "current_player out of [0, num_players)")
    _expect((raw.step_count[live] == s.step_count[live] + 1).all(), env,
            "step_count not incremented by 1 on a legal step")
    _expect((s.step_count <= env.max_episode_steps).all(), env,
            "step_count exceeds max_episode_steps")
    at_limit = raw.step_count[live] >= env.max_episode_steps
    _expect((raw.truncated[live] == (at_limit & ~raw.terminated[live])).all(), env,
            "truncated is not (step_count >= max_episode_steps and not terminated)")
    _expect(not (raw.terminated & raw.truncated).any(), env, "terminated and truncated both set")
    _same(env, _take(n, live), _take(raw, live),
          "AutoReset.step differs from env.step on a live state")

    # Absorbing: every finished state is returned unchanged with reward 0, for every action.
    absorbed = _take(s, done).replace(reward=np.zeros_like(s.reward[done]))
    for action in range(env.num_actions):
        out = vstep(s, np.full(a.shape, action, np.int32))
        _same(env, _take(jax.device_get(out), done), absorbed,
              f"finished state not absorbing under action {action}")

    # An illegal action on a live state is a detectable terminal no-op.
    rows = live & ~s.legal_action_mask.all(axis=-1)
    if rows.any():
        bad = np.argmin(s.legal_action_mask, axis=-1).astype(np.int32)
        out = _take(jax.device_get(vstep(s, bad)), rows)
        before = _take(s, rows)
        ones = np.ones_like(before.terminated)
        _same(env, out, before.replace(reward=np.zeros_like(before.reward), terminated=ones,
                                       illegal_action=ones),
              "an illegal action did not leave the game unchanged, terminated and flagged")

    # No retrace: every call of the jitted step above (with new values each time) hit one trace.
    step(first, jnp.zeros((), jnp.int32))
    _expect(len(traces) == 1, env, f"jitted step traced {len(traces)} times for calls with new "
            "values (do dtypes or weak types change between states?)")
