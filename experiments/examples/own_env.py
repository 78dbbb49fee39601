"""Bring your own environment: a pure-JAX env in about 30 lines, checked, then trained.

    python experiments/examples/own_env.py [--steps 2000] [--seeds 2] [--variant m0offv]

``Corridor`` is a one-player corridor of ``length`` cells: the agent starts in cell 0, action 1
steps right, action 0 steps left (a no-op at the wall), and reaching the last cell gives reward
1 and ends the episode; it is truncated after ``2 * length`` moves. It follows the env contract
of ``offzero.envs.core`` (``core.finish_step`` makes finished states absorbing, counts steps and
truncates), so ``check_env`` passes and ``make_train(cfg, env=Corridor())`` trains on it. The
config's preset (``env=minigrid``, the closest paper game) sets the hyperparameters.
"""

from __future__ import annotations

import argparse
import sys

import jax
import jax.numpy as jnp

from offzero.envs.core import State, check_action, finish_step


class Corridor:
    name, num_actions, num_players = "corridor", 2, 1

    def __init__(self, length: int = 6):
        self.length, self.observation_shape, self.max_episode_steps = length, (length,), 2 * length

    def reset(self, key: jax.Array) -> State:
        del key  # deterministic start
        false = jnp.zeros((), jnp.bool_)
        return State(observation=jax.nn.one_hot(0, self.length), reward=jnp.zeros(()),
                     terminated=false, truncated=false, legal_action_mask=jnp.ones(2, jnp.bool_),
                     current_player=jnp.zeros((), jnp.int32), step_count=jnp.zeros((), jnp.int32),
                     illegal_action=false, inner=jnp.zeros((), jnp.int32))

    def step(self, state: State, action: jax.Array) -> State:
        action = check_action(self, action)
        pos = jnp.clip(state.inner + 2 * action - 1, 0, self.length - 1)
        goal = pos == self.length - 1
        new = state.replace(observation=jax.nn.one_hot(pos, self.length), inner=pos,
                            reward=goal.astype(jnp.float32), terminated=goal)
        return finish_step(self, state, action, new)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="train steps per seed")
    parser.add_argument("--seeds", type=int, default=2, help="seeds, trained as one vmapped program")
    parser.add_argument("--variant", default="m0offv", help="muzero, m0offv, decay, ...")
    args = parser.parse_args(argv)
    from offzero.config import Config, ConfigError, resolve
    from offzero.envs import check_env
    from offzero.train import make_train

    env = Corridor()
    check_env(env)  # the contract: absorbing ends, masks, jit == eager, vmap == loop, ...
    print("check_env(Corridor): ok", flush=True)
    try:
        cfg = resolve(Config(env="minigrid", variant=args.variant, steps=args.steps,
                             eval_every=max(1, args.steps // 4), seeds=args.seeds))
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    trainer = make_train(cfg, env=env)
    keys = jnp.stack([jax.random.PRNGKey(s) for s in range(args.seeds)])
    state, metrics = jax.jit(jax.vmap(trainer.train))(keys)  # the whole run, every seed at once
    for call, (step, ret) in enumerate(zip(metrics["train_step"].T, metrics["eval_return"].T,
                                           strict=True)):
        print(f"call {call}: train_step {step.tolist()} eval_return {ret.tolist()}")
    print(f"final eval return (best possible 1.0): {float(metrics['eval_return'][:, -1].mean()):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
