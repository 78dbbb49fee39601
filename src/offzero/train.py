"""The compiled MuZero loop: self-play, replay, targets, updates and test games (one seed).

``make_train(config)`` returns a :class:`Trainer` whose functions are pure and written for one
seed; the caller vmaps them over seeds (and variants) and jits them:

    trainer = make_train(cfg)
    state = jax.jit(jax.vmap(trainer.init))(keys)            # [S] seeds
    state, metrics = jax.jit(jax.vmap(trainer.run))(state)   # one host call = many moves
    results = jax.jit(jax.vmap(trainer.evaluate))(state, eval_keys)

``trainer.train(key)`` is the whole run as a single program (a ``lax.scan`` over host calls).
A *move* is one lock-step step of the ``num_envs`` self-play games followed by
``train_ratio * num_envs`` train steps, so the ratio of train steps to env steps is fixed.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import mctx
import optax
from flax import struct

from offzero import offpolicy, replay, targets
from offzero.config import DECAY_BOUNDARIES, Config, base_weights, decays, updates_per_move
from offzero.envs import make as make_env
from offzero.envs.opponents import get_opponent
from offzero.greedy_path import extend_greedy_path, greedy_path
from offzero.loss import apply_train, normalise_weights, trajectory_loss, unroll_train
from offzero.networks import MuZeroNet, Network, ResNetMuZeroNet
from offzero.search import (
    QTRANSFORMS,
    make_recurrent_fn,
    make_root_fn,
    make_search,
    root_value,
    select_action,
    visit_policy,
)
from offzero.support import support_to_scalar


@struct.dataclass
class TrainState:
    params: Any
    opt_state: Any
    buffer: replay.ReplayBuffer
    env_state: Any  # offzero.envs.State with leading [E]
    slots: jax.Array  # [E] replay slot of each running game
    key: jax.Array
    train_step: jax.Array  # [] completed updates
    env_steps: jax.Array  # [] environment steps taken
    weights: jax.Array  # [4] starting (alpha, beta, gamma, delta)
    decay: jax.Array  # [4] 1.0 where that weight follows the game's decay schedule, else 0.0


class Trainer(NamedTuple):
    config: Config
    env: Any
    net: Network
    init: Callable  # (key, weights [4] | None, decay [4] | None) -> TrainState
    run: Callable  # (TrainState) -> (TrainState, metrics of the call)
    evaluate: Callable  # (TrainState, key) -> dict of test-game results
    test_move: Callable  # (params, states [n], search key, opponent key, noise) -> actions [n]
    train: Callable  # (key) -> (TrainState, metrics per host call)
    train_step: Callable  # (TrainState, key) -> (TrainState, (metrics, did_update))
    self_play_move: Callable  # (TrainState, key) -> (TrainState, path statistics)
    moves_per_call: int
    num_calls: int


def make_network(cfg: Config, num_actions: int, observation_shape: tuple[int, ...]) -> Network:
    """The fully connected model (``network=fc``) or the residual one (``network=resnet``,
    which needs the env's ``observation_shape``)."""
    if cfg.network == "resnet":
        return ResNetMuZeroNet(
            num_actions=num_actions,
            support_size=cfg.support_size,
            observation_shape=tuple(observation_shape),
            blocks=cfg.resnet_blocks,
            channels=cfg.resnet_channels,
            reduced_channels=cfg.resnet_reduced_channels,
            head_layers=tuple(cfg.resnet_head_layers),
            batch_norm=cfg.resnet_batch_norm,
            action_plane=cfg.resnet_action_plane,
        )
    return MuZeroNet(
        num_actions=num_actions,
        encoding_size=cfg.encoding_size,
        support_size=cfg.support_size,
        representation_layers=tuple(cfg.representation_layers),
        dynamics_layers=tuple(cfg.dynamics_layers),
        reward_layers=tuple(cfg.reward_layers),
        value_layers=tuple(cfg.value_layers),
        policy_layers=tuple(cfg.policy_layers),
    )


def lr_schedule(cfg: Config) -> optax.Schedule:
    """lr_init * rate^(step / decay_steps), continuous (muzero-general, SPEC §4.3)."""
    return optax.exponential_decay(cfg.lr_init, cfg.lr_decay_steps, cfg.lr_decay_rate)


def make_optimizer(cfg: Config) -> optax.GradientTransformation:
    """Adam with coupled L2 (torch ``Adam(weight_decay)``) and :func:`lr_schedule`."""
    return optax.chain(
        optax.add_decayed_weights(cfg.weight_decay),
        optax.scale_by_adam(b1=0.9, b2=0.999, eps=1e-8),
        optax.scale_by_learning_rate(lr_schedule(cfg)),
    )


def temperature_at(cfg: Config, train_step: jax.Array) -> jax.Array:
    """Visit-count temperature as a function of the training step (SPEC §2.6)."""
    bounds = jnp.asarray([f * cfg.steps for f in cfg.temperature_fractions], jnp.float32)
    temps = jnp.asarray(cfg.temperatures, jnp.float32)
    return temps[jnp.sum(train_step >= bounds)]


def decay_mask(cfg: Config) -> jax.Array:
    """``[4]`` 1.0 for the weights that the variant decays (gamma; delta too for decay_vp)."""
    decay_gamma, decay_delta = decays(cfg)
    return jnp.asarray([0.0, 0.0, float(decay_gamma), float(decay_delta)], jnp.float32)


def weights_at(cfg: Config, weights: jax.Array, decay: jax.Array, train_step: jax.Array):
    """(alpha, beta, gamma, delta) at ``train_step``: the entries with ``decay`` = 1 follow the
    game's piecewise-constant schedule x1, x0.5, x0 (SPEC §6.7), an optax schedule inside jit.
    Both arrays are traced, so variants (decaying or not) can share one vmapped program."""
    b1, b2 = DECAY_BOUNDARIES[cfg.env]
    factor = optax.piecewise_constant_schedule(1.0, {b1: 0.5, b2: 0.0})(train_step)
    return weights * jnp.where(decay > 0, factor, 1.0)


def offpolicy_enabled(cfg: Config) -> bool:
    """Whether the simulated (greedy-path) targets are built: ``cfg.offpolicy`` if set, else
    whenever the variant's gamma or delta is > 0."""
    if cfg.offpolicy is not None:
        return cfg.offpolicy
    _, _, gamma, delta = base_weights(cfg)
    return gamma > 0 or delta > 0


def make_train(cfg: Config) -> Trainer:
    env = make_env(cfg.env, **({"n": cfg.n} if cfg.env == "minigrid" else {}))
    two_player = env.num_players == 2
    num_actions = env.num_actions
    net = make_network(cfg, num_actions, env.observation_shape)
    tx = make_optimizer(cfg)
    E, K, B = cfg.num_envs, cfg.num_unroll_steps, cfg.batch_size
    upm = updates_per_move(cfg)
    search_kwargs = dict(
        discount=cfg.discount, two_player=two_player, dirichlet_alpha=cfg.dirichlet_alpha,
        dirichlet_fraction=cfg.dirichlet_fraction, pb_c_init=cfg.pb_c_init,
        pb_c_base=cfg.pb_c_base, qtransform=cfg.qtransform, root_selection=cfg.root_selection,
    )
    search = make_search(net, num_simulations=cfg.num_simulations, **search_kwargs)
    target_kwargs = dict(num_unroll_steps=K, td_steps=cfg.td_steps, discount=cfg.discount,
                         two_player=two_player, num_actions=num_actions)
    opponent = get_opponent(cfg.opponent) if two_player else None
    # The simulated targets cost a greedy path, extra searches and a second unroll: only built
    # when some weight on them can be non-zero (vmapped variants pass weights explicitly).
    uses_offpolicy = offpolicy_enabled(cfg)
    # Greedy paths are kept up to K + td_steps nodes (variable look-ahead), and at least K;
    # offpolicy_path=unroll keeps K, as Algorithm 2 steps its clone only K times (SPEC 6.4).
    path_len = max(K, min(K + cfg.td_steps, cfg.num_simulations + K))
    if cfg.offpolicy_path == "unroll":
        path_len = K
    recurrent_fn = make_recurrent_fn(net, cfg.discount, two_player)
    plain_root_fn = make_root_fn(net)
    offpolicy_kwargs = dict(num_unroll_steps=K, td_steps=cfg.td_steps, discount=cfg.discount,
                            two_player=two_player, bootstrap=cfg.offpolicy_bootstrap,
                            past_end=cfg.offpolicy_end)
    v_reset = jax.vmap(env.reset)
    v_step = jax.vmap(env.step)

    # ---------------------------------------------------------------- init
    def init(key, weights=None, decay=None):
        k_net, k_env, key = jax.random.split(key, 3)
        dummy_obs = jnp.zeros((1, *env.observation_shape), jnp.float32)
        params = net.init(k_net, dummy_obs, jnp.zeros((1,), jnp.int32))
        extras = offpolicy.extras_spec(K, num_actions) if uses_offpolicy else None
        buffer = replay.init(cfg.buffer_size, env.max_episode_steps, env.observation_shape,
                             num_actions, extras)
        buffer, slots = replay.allocate(buffer, jnp.ones((E,), bool))
        if weights is None:
            weights = jnp.asarray(base_weights(cfg), jnp.float32)
        if decay is None:
            decay = decay_mask(cfg)
        return TrainState(
            params=params, opt_state=tx.init(params), buffer=buffer,
            env_state=v_reset(jax.random.split(k_env, E)), slots=slots, key=key,
            train_step=jnp.zeros((), jnp.int32), env_steps=jnp.zeros((), jnp.int32),
            weights=jnp.asarray(weights, jnp.float32), decay=jnp.asarray(decay, jnp.float32),
        )

    # ---------------------------------------------------------------- self-play
    def simulated_targets(params, key, tree, state):
        """Greedy path of each tree, extended to K at its leaf, replayed on the env at s_t."""
        k_extend, k_targets = jax.random.split(key)
        path = greedy_path(tree, path_len)
        path, info = extend_greedy_path(
            path, params=params, rng_key=k_extend,
            root_fn=lambda p, _key, emb: plain_root_fn(p, emb), recurrent_fn=recurrent_fn,
            min_len=K, num_simulations=cfg.extension_simulations,
            qtransform=QTRANSFORMS[cfg.qtransform], pb_c_init=cfg.pb_c_init,
            pb_c_base=cfg.pb_c_base,
        )
        sim = jax.vmap(lambda s, p, k: offpolicy.offpolicy_targets(env, s, p, k, **offpolicy_kwargs))(
            state, path, jax.random.split(k_targets, E))
        stats = dict(
            path_len_before=jnp.mean(info.lengths_before.astype(jnp.float32)),
            path_len_after=jnp.mean(info.lengths_after.astype(jnp.float32)),
            frac_extended=jnp.mean(info.extended.astype(jnp.float32)),
        )
        return offpolicy.as_extras(sim), stats

    def self_play_move(ts: TrainState, key):
        k_search, k_act, k_reset, k_sim = jax.random.split(key, 4)
        state = ts.env_state
        out = search(ts.params, k_search, state.observation, state.legal_action_mask, True)
        tree = out.search_tree
        visits = tree.children_visits[:, mctx.Tree.ROOT_INDEX]
        action = select_action(k_act, visits, temperature_at(cfg, ts.train_step))
        nxt = v_step(state, action)
        # The clone starts from s_t (before the real action, SPEC §7.4), or from s_t+1 as the
        # paper's Algorithm 2 is written (off by one step; kept to reproduce its results).
        clone = state if cfg.offpolicy_clone == "before" else nxt
        extras, stats = (simulated_targets(ts.params, k_sim, tree, clone) if uses_offpolicy
                         else (None, {}))
        buf = replay.write_step(
            ts.buffer, ts.slots, state.step_count, jnp.ones((E,), bool), state.observation,
            action, nxt.reward, root_value(tree), visit_policy(tree), state.current_player,
            state.legal_action_mask, extras,
        )
        finished = nxt.done
        buf = replay.finish(
            buf, ts.slots, nxt.step_count, nxt.observation, nxt.current_player,
            nxt.legal_action_mask, finished, td_steps=cfg.td_steps, discount=cfg.discount,
            two_player=two_player, per_alpha=cfg.per_alpha,
        )
        fresh = v_reset(jax.random.split(k_reset, E))
        env_state = jax.tree.map(
            lambda f, s: jnp.where(finished.reshape((E,) + (1,) * (s.ndim - 1)), f, s), fresh, nxt
        )
        buf, new_slots = replay.allocate(buf, finished)
        ts = ts.replace(
            buffer=buf, env_state=env_state, slots=jnp.where(finished, new_slots, ts.slots),
            env_steps=ts.env_steps + E,
        )
        return ts, stats

    # ---------------------------------------------------------------- training
    def value_of(params, obs):
        s = net.apply(params, obs, method="represent")
        _, value_logits = net.apply(params, s, method="predict")
        return support_to_scalar(value_logits, cfg.support_size)

    def loss_fn(params, obs, tg: targets.Targets, sim, is_weight, weights):
        # Training mode: a net with BatchNorm normalises by the batch here (and only here), and
        # its running averages are threaded through and returned (without: plain applies).
        s0, variables = apply_train(net, params, obs, method="represent")
        losses = dict(support_size=cfg.support_size, value_loss_weight=cfg.value_loss_weight)
        real_unroll, variables = unroll_train(net, variables, s0, tg.actions)
        real = trajectory_loss(real_unroll, tg.value, tg.reward,
                               tg.policy, tg.grad_scale, **losses)
        w = normalise_weights(weights)
        per_sample = w[0] * real.value + w[1] * real.policy
        metrics = dict(
            value_loss=jnp.mean(real.value_ce), reward_loss=jnp.mean(real.reward_ce),
            policy_loss=jnp.mean(real.policy_ce),
        )
        if sim is not None:  # the greedy-path unroll from the same representation
            sim_unroll, variables = unroll_train(net, variables, s0, sim.actions)
            simulated = trajectory_loss(
                sim_unroll, sim.value, sim.reward, sim.policy, jnp.full((B,), float(K)), **losses)
            per_sample = per_sample + w[2] * simulated.value + w[3] * simulated.policy
            metrics.update(
                sim_value_loss=jnp.mean(simulated.value_ce),
                sim_reward_loss=jnp.mean(simulated.reward_ce),
                sim_policy_loss=jnp.mean(simulated.policy_ce),
                z0_gap=jnp.mean(jnp.abs(sim.value[:, 0] - tg.value[:, 0])),
            )
        loss = jnp.mean(is_weight * per_sample)
        return loss, (real.predicted_values, dict(metrics, loss=loss), variables.get("batch_stats"))

    def train_step(ts: TrainState, key):
        k_sample, k_target = jax.random.split(key)
        buf = ts.buffer
        g, pos, is_weight = replay.sample(buf, k_sample, B)
        bpos = jax.vmap(lambda gi, pi: targets.bootstrap_positions(buf, gi, pi, K, cfg.td_steps))(
            g, pos)
        obs_b = buf.obs[g[:, None], bpos].reshape((B * (K + 1), *env.observation_shape))
        v_boot = jax.lax.stop_gradient(value_of(ts.params, obs_b)).reshape(B, K + 1)
        tg = targets.make_targets(buf, g, pos, v_boot, k_target, **target_kwargs)
        weights = weights_at(cfg, ts.weights, ts.decay, ts.train_step)
        sim = (offpolicy.from_extras(replay.gather_extras(buf, g, pos)) if uses_offpolicy
               else None)
        grads, (pred_v, metrics, batch_stats) = jax.grad(loss_fn, has_aux=True)(
            ts.params, buf.obs[g, pos], tg, sim, is_weight, weights)
        updates, opt_state = tx.update(grads, ts.opt_state, ts.params)
        params = optax.apply_updates(ts.params, updates)
        if batch_stats is not None:  # running averages: replaced, never optimised
            params = dict(params, batch_stats=batch_stats)
        priority = jnp.abs(pred_v - tg.value) ** cfg.per_alpha
        do = replay.can_sample(buf) & (ts.train_step < cfg.steps)
        keep = lambda new, old: jax.tree.map(lambda a, b: jnp.where(do, a, b), new, old)
        metrics = dict(metrics, lr=lr_schedule(cfg)(ts.train_step))
        metrics.update({f"w_{n}": w for n, w in zip("abgd", normalise_weights(weights), strict=True)})
        ts = ts.replace(
            params=keep(params, ts.params), opt_state=keep(opt_state, ts.opt_state),
            buffer=replay.update_priorities(buf, g, pos, priority, active=do),
            train_step=ts.train_step + do.astype(jnp.int32),
        )
        return ts, (metrics, do)

    def move(ts: TrainState, _):
        key, k_play, k_train = jax.random.split(ts.key, 3)
        ts, play_stats = self_play_move(ts.replace(key=key), k_play)
        ts, (metrics, did) = jax.lax.scan(train_step, ts, jax.random.split(k_train, upm))
        n = jnp.maximum(jnp.sum(did), 1)
        metrics = jax.tree.map(lambda m: jnp.sum(jnp.where(did, m, 0.0)) / n, metrics)
        return ts, (metrics, play_stats, jnp.sum(did))

    moves_per_call = max(1, -(-cfg.eval_every // upm))

    def run(ts: TrainState):
        ts, (metrics, play_stats, did) = jax.lax.scan(move, ts, None, length=moves_per_call)
        n = jnp.maximum(jnp.sum(did), 1)
        metrics = jax.tree.map(lambda m: jnp.sum(m * did) / n, metrics)
        return ts, dict(metrics, **jax.tree.map(jnp.mean, play_stats))

    # ---------------------------------------------------------------- evaluation
    def test_move(params, state, k_search, k_opp, noise: bool = cfg.eval_noise):
        """The action ``[n]`` of each of ``n`` test games: MuZero's search at temperature 0 (the
        most visited root child) and, in two-player games, ``cfg.opponent`` on its turns."""
        out = search(params, k_search, state.observation, state.legal_action_mask, noise)
        visits = out.search_tree.children_visits[:, mctx.Tree.ROOT_INDEX]
        action = jnp.argmax(visits, axis=-1).astype(jnp.int32)
        if two_player:
            opp = jax.vmap(opponent)(state, jax.random.split(k_opp, action.shape[0]))
            action = jnp.where(state.current_player == 0, action, opp)
        return action

    def evaluate(ts: TrainState, key):
        """``eval_episodes`` test games at temperature 0 (MuZero moves first in TicTacToe)."""
        n = cfg.eval_episodes
        k_reset, key = jax.random.split(key)
        state = v_reset(jax.random.split(k_reset, n))
        zeros = jnp.zeros((n,), jnp.float32)

        def cond(carry):
            state, *_ , t = carry
            return jnp.any(~state.done) & (t < env.max_episode_steps)

        def body(carry):
            state, ret_agent, ret_opp, key, t = carry
            key, k_search, k_opp = jax.random.split(key, 3)
            action = test_move(ts.params, state, k_search, k_opp)
            agent_moves = state.current_player == 0
            nxt = v_step(state, action)
            ret_agent = ret_agent + jnp.where(agent_moves, nxt.reward, 0.0)
            ret_opp = ret_opp + jnp.where(agent_moves, 0.0, nxt.reward)
            return nxt, ret_agent, ret_opp, key, t + 1

        state, ret_agent, ret_opp, _, _ = jax.lax.while_loop(
            cond, body, (state, zeros, zeros, key, jnp.zeros((), jnp.int32)))
        result = dict(eval_return=jnp.mean(ret_agent))
        if two_player:
            result.update(
                win=jnp.mean(ret_agent > 0), loss_rate=jnp.mean(ret_opp > 0),
                draw=jnp.mean((ret_agent == 0) & (ret_opp == 0)),
                muzero_reward=jnp.mean(ret_agent), opponent_reward=jnp.mean(ret_opp),
            )
        return result

    # Training waits for the first finished game, so allow for one longest game of warm-up.
    num_calls = -(-cfg.steps // (moves_per_call * upm)) + -(-env.max_episode_steps // moves_per_call)

    def train(key, weights=None, decay=None):
        ts = init(key, weights, decay)

        def call(ts, eval_key):
            ts, metrics = run(ts)
            results = evaluate(ts, eval_key)
            return ts, dict(metrics, **results, train_step=ts.train_step, env_steps=ts.env_steps)

        eval_keys = jax.random.split(jax.random.fold_in(key, 1), num_calls)
        return jax.lax.scan(call, ts, eval_keys)

    return Trainer(cfg, env, net, init, run, evaluate, test_move, train, train_step,
                   self_play_move, moves_per_call, num_calls)
