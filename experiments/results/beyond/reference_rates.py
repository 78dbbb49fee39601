"""Reference figures for the results beyond the paper: W/D/L of the first player over 1,000
Connect Four games of random against random, random against the 2-ply search (``ply2``), and
``ply2`` against random, so that MuZero's rates against each opponent can be read against
random play's; and the return of a uniformly random policy on Acrobot-v1 (1,000 episodes).

    python experiments/results/beyond/reference_rates.py   # needs the pgx and gymnax extras
"""

import jax
import jax.numpy as jnp

from offzero.envs.adapters import make
from offzero.envs.opponents import get_opponent
from offzero.testgames import outcomes

GAMES = 1000


def first_player_rates(env, first, second, key):
    """``[win, draw, loss]`` of ``first`` (player 0) against ``second`` over ``GAMES`` games."""
    k_reset, key = jax.random.split(key)
    state = jax.vmap(env.reset)(jax.random.split(k_reset, GAMES))

    def step(carry, k):
        state, returns = carry
        k0, k1 = jax.random.split(k)
        a0 = jax.vmap(first)(state, jax.random.split(k0, GAMES))
        a1 = jax.vmap(second)(state, jax.random.split(k1, GAMES))
        mover = state.current_player
        nxt = jax.vmap(env.step)(state, jnp.where(mover == 0, a0, a1))
        return (nxt, returns + jax.nn.one_hot(mover, 2) * nxt.reward[:, None]), None

    returns = jnp.zeros((GAMES, 2))
    (_, returns), _ = jax.lax.scan(step, (state, returns),
                                   jax.random.split(key, env.max_episode_steps))
    result = outcomes(returns[:, 0], returns[:, 1], two_player=True)  # the test games' rule
    return jnp.stack([result["win"], result["draw"], result["loss_rate"]])


def random_policy_returns(env, key):
    """``[GAMES]`` the summed rewards of uniformly random episodes of a one-player env."""

    def episode(key):
        k_reset, key = jax.random.split(key)

        def step(carry, k):
            state, ret = carry
            nxt = env.step(state, jax.random.randint(k, (), 0, env.num_actions))
            return (nxt, ret + nxt.reward), None

        (_, ret), _ = jax.lax.scan(step, (env.reset(k_reset), 0.0),
                                   jax.random.split(key, env.max_episode_steps))
        return ret

    return jax.vmap(episode)(jax.random.split(key, GAMES))


def main():
    env = make("pgx:connect_four")
    rnd, ply2 = get_opponent("random", env), get_opponent("ply2", env)
    for name, first, second in [("random vs random", rnd, rnd), ("random vs ply2", rnd, ply2),
                                ("ply2 vs random", ply2, rnd)]:
        rates = jax.jit(lambda k, a=first, b=second: first_player_rates(env, a, b, k))(
            jax.random.PRNGKey(0))
        print(f"{name:18s} first player W/D/L {' / '.join(f'{float(x):.3f}' for x in rates)}")
    acrobot = make("gymnax:Acrobot-v1")
    returns = jax.jit(lambda k: random_policy_returns(acrobot, k))(jax.random.PRNGKey(0))
    print(f"Acrobot-v1, uniformly random policy: mean return {float(returns.mean()):.1f}, "
          f"{float((returns > -acrobot.max_episode_steps).mean()):.3f} of episodes reach the goal")


if __name__ == "__main__":
    main()
