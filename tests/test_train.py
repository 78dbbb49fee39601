"""End-to-end tests of the compiled loop (small configs; the learning proofs are in BUILD_NOTES)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from offzero.config import Config, resolve
from offzero.envs import make as make_env
from offzero.train import decay_mask, make_train, weights_at

TINY = dict(env="minigrid", n=3, steps=40, eval_every=20, eval_episodes=4, num_envs=2,
            buffer_size=40, batch_size=8)


@pytest.fixture(scope="module")
def tiny():
    """One small off-policy-enabled program, compiled once for the whole module."""
    cfg = resolve(Config(**TINY, variant="m0offv"))
    trainer = make_train(cfg)
    return cfg, jax.jit(trainer.train), jax.jit(jax.vmap(trainer.train))


def test_two_variants_vmapped_equal_separate_runs(tiny):
    cfg, single_train, vmapped_train = tiny
    weights = jnp.array([[1.0, 1.0, 0.0, 0.0], [1.0, 1.0, 1.0, 0.0]])
    key = jax.random.PRNGKey(3)
    _, both = vmapped_train(jnp.stack([key, key]), weights)
    for i in range(2):
        _, single = single_train(key, weights[i])
        for name in ("eval_return", "loss", "value_loss", "sim_value_loss", "w_g"):
            np.testing.assert_allclose(both[name][i], single[name], rtol=2e-4, atol=1e-5,
                                       err_msg=name)
    # the two variants really differ (gamma' = 0 vs 0.5)
    np.testing.assert_allclose(both["w_g"][:, -1], [0.0, 0.5])
    assert not np.allclose(both["loss"][0], both["loss"][1])
    assert int(both["train_step"][0, -1]) == cfg.steps


def test_same_seed_same_numbers(tiny):
    _, single_train, _ = tiny
    w = jnp.array([1.0, 1.0, 1.0, 0.0])
    _, a = single_train(jax.random.PRNGKey(0), w)
    _, b = single_train(jax.random.PRNGKey(0), w)
    _, c = single_train(jax.random.PRNGKey(1), w)
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    assert not np.array_equal(a["loss"], c["loss"])


def test_decay_schedule_inside_jit():
    cfg = resolve(Config(env="minigrid", n=3, variant="decay"))
    w0 = jnp.array([1.0, 1.0, 1.0, 0.0])
    np.testing.assert_array_equal(decay_mask(cfg), [0, 0, 1, 0])
    at = jax.jit(lambda s: weights_at(cfg, w0, decay_mask(cfg), s))
    np.testing.assert_allclose(at(0), [1, 1, 1, 0])
    np.testing.assert_allclose(at(4999), [1, 1, 1, 0])
    np.testing.assert_allclose(at(5000), [1, 1, 0.5, 0])
    np.testing.assert_allclose(at(10000), [1, 1, 0, 0])
    vp = resolve(Config(env="cartpole", variant="decay_vp"))
    np.testing.assert_array_equal(decay_mask(vp), [0, 0, 1, 1])
    np.testing.assert_allclose(weights_at(vp, jnp.ones(4), decay_mask(vp), 7000), [1, 1, 0.5, 0.5])
    np.testing.assert_allclose(weights_at(vp, jnp.ones(4), decay_mask(vp), 12500), [1, 1, 0, 0])
    # a non-decaying variant in the same program: the mask is data, not code
    np.testing.assert_allclose(weights_at(vp, jnp.ones(4), jnp.zeros(4), 12500), [1, 1, 1, 1])


def test_resnet_trains_tictactoe_with_the_simulated_targets():
    """``network=resnet`` (with its BatchNorm) runs the whole loop (search, greedy paths, both
    unrolls in training mode, test games) and the running averages move."""
    cfg = resolve(Config(env="tictactoe", network="resnet", resnet_channels=4,
                         resnet_reduced_channels=2, resnet_batch_norm=True, variant="m0all",
                         steps=24, eval_every=12, eval_episodes=2, buffer_size=16))
    trainer = make_train(cfg)
    start = trainer.init(jax.random.PRNGKey(0))
    state, metrics = jax.jit(trainer.train)(jax.random.PRNGKey(0))
    assert state.params["params"]["represent_conv"]["kernel"].shape == (3, 3, 3, 4)
    assert int(metrics["train_step"][-1]) == 24
    for name in ("loss", "value_loss", "sim_value_loss", "sim_policy_loss"):
        assert np.all(np.isfinite(metrics[name])), name
    assert float(np.max(metrics["loss"])) > 0  # (calls without a train step log 0)
    var = state.params["batch_stats"]["dynamics_bn"]["var"]
    assert not np.allclose(var, start.params["batch_stats"]["dynamics_bn"]["var"])
    assert np.all(np.asarray(var) > 0)


def _random_policy_return(n, episodes=2000):
    env = make_env("minigrid", n=n)

    def episode(key):
        state = env.reset(key)

        def step(carry, k):
            s, ret = carry
            s = env.step(s, jax.random.randint(k, (), 0, 2))
            return (s, ret + s.reward), None

        (_, ret), _ = jax.lax.scan(step, (state, 0.0), jax.random.split(key, env.max_episode_steps))
        return ret

    return float(jnp.mean(jax.vmap(episode)(jax.random.split(jax.random.PRNGKey(0), episodes))))


@pytest.mark.slow
def test_muzero_learns_minigrid3():
    """Short learning test: 2 seeds, 1500 train steps.

    A uniform random policy already reaches the 3x3 goal in ~78% of episodes (2 slack moves in
    2N), so "far above random" means near-optimal play: >= 9.5 of 10, where random gets ~7.9.
    """
    cfg = resolve(Config(env="minigrid", n=3, steps=1500, eval_every=500, seeds=2,
                         eval_episodes=16))
    trainer = make_train(cfg)
    keys = jnp.stack([jax.random.PRNGKey(0), jax.random.PRNGKey(1)])
    _, metrics = jax.jit(jax.vmap(trainer.train))(keys)
    final = np.asarray(metrics["eval_return"][:, -1])
    random_return = _random_policy_return(3)
    assert 7.0 < random_return < 8.5
    assert final.mean() >= 9.5, (final, random_return)


@pytest.mark.slow
def test_muzero_learns_minigrid6_slow():
    """MiniGrid 6x6, 2 seeds, 8000 steps: a random policy scores ~6.1 (12 moves for 10 needed);
    the last three evaluations must average >= 8.5 (the 4-seed 20k run sits at ~10 from 5k)."""
    cfg = resolve(Config(env="minigrid", n=6, seeds=2, steps=8000, eval_every=1000))
    trainer = make_train(cfg)
    keys = jnp.stack([jax.random.PRNGKey(0), jax.random.PRNGKey(1)])
    _, metrics = jax.jit(jax.vmap(trainer.train))(keys)
    assert _random_policy_return(6) < 6.5
    assert float(np.mean(metrics["eval_return"][:, -3:])) >= 8.5
