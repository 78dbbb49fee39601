"""One typed config, the paper's per-game presets, the variants, and validation.

Every field left ``None`` is filled from the preset of the chosen game (the paper's parameters of
section 4; docs/decisions.md for the ambiguous ones),
so ``Config(env="cartpole")`` after :func:`resolve` is the paper's Cartpole run. Library envs
(``env=pgx:<id>``, ``gymnax:<id>``, ``navix:<id>``, see ``offzero.envs.adapters``) take the preset
of their id, else their library's, and the decay schedule of their closest paper game. Shape-setting
fields (simulations, unroll steps, batch, grid size, ...) are static Python values; the loss
weights alpha, beta, gamma, delta become arrays inside the compiled program, so variants can be
vmapped like seeds.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

ENVS = ("cartpole", "minigrid", "tictactoe")  # the paper's games; library envs are "<lib>:<id>"
SEARCHES = ("muzero", "gumbel")
VARIANTS = ("muzero", "m0off", "m0gb", "m0offv", "m0all", "decay", "decay_vp")
QTRANSFORMS = ("parent_siblings", "tree_minmax", "tree_minmax_root")

# (alpha, beta, gamma, delta) of the paper's Table 1; the decaying variants start from these weights.
VARIANT_WEIGHTS = {
    "muzero": (1.0, 1.0, 0.0, 0.0),
    "m0off": (0.0, 0.0, 1.0, 1.0),
    "m0gb": (0.0, 1.0, 1.0, 0.0),
    "m0offv": (1.0, 1.0, 1.0, 0.0),
    "m0all": (1.0, 1.0, 1.0, 1.0),
    "decay": (1.0, 1.0, 1.0, 0.0),
    "decay_vp": (1.0, 1.0, 1.0, 1.0),
}

# Piecewise-constant decay of gamma (and delta for decay_vp), the paper's Table 2: boundaries in train
# steps, multiplying the starting weight by 1, 0.5, then 0. Keyed by paper game (:func:`game_of`).
DECAY_BOUNDARIES = {"cartpole": (6250, 12500), "tictactoe": (6250, 12500), "minigrid": (5000, 10000)}

# The paper game closest to a library env: its decay boundaries, its summary figures (Cartpole's
# steps until solved), its variants (decay_vp is Cartpole's). Per id, else per library.
CLOSEST_GAME = {
    "pgx:tic_tac_toe": "tictactoe", "pgx:connect_four": "tictactoe", "pgx": "tictactoe",
    "gymnax:CartPole-v1": "cartpole", "gymnax": "cartpole", "navix": "minigrid",
}
OPPONENTS = ("expert", "random", "minimax")  # offzero's TicTacToe opponents (envs/opponents.py)
PLY_OPPONENTS = tuple(f"ply{k}" for k in range(1, 5))  # k-ply search of any env (envs/kply.py)


@dataclass
class Config:
    """A training run. ``None`` means "the paper's value for this game" (see ``PRESETS``)."""

    env: str = "minigrid"  # cartpole | minigrid | tictactoe | pgx:<id> | gymnax:<id> | navix:<id>
    n: int | None = None  # MiniGrid side length (minigrid only; default 6)
    variant: str = "muzero"  # muzero m0off m0gb m0offv m0all decay decay_vp
    seeds: int = 1  # seeds trained at once (a vmap axis)
    seed: int = 0  # first seed; seed i uses PRNGKey(seed + i)
    steps: int | None = None  # training steps (paper: 25k, 15k for MiniGrid n<=4, 20k n>=5)
    # Loss weights; None = the variant's. Given explicitly they override the variant.
    alpha: float | None = None  # weight of the real (on-policy) value loss
    beta: float | None = None  # weight of the real policy loss
    gamma: float | None = None  # weight of the simulated (greedy-path) value loss
    delta: float | None = None  # weight of the simulated policy loss
    # Self-play and search.
    search: str = "muzero"  # muzero (pUCT, visit-count targets) | gumbel (mctx.gumbel_muzero_policy)
    num_envs: int | None = None  # parallel self-play environments per seed
    train_ratio: float | None = None  # train steps per environment step
    actor_lag: int = 0  # self-play's params refreshed every this many updates (0..lag-1 old); 0 = current
    num_simulations: int | None = None  # MCTS simulations per move
    discount: float | None = None  # reward discount (1 for TicTacToe)
    dirichlet_alpha: float | None = None  # root Dirichlet noise concentration
    dirichlet_fraction: float = 0.25  # root noise mixing fraction
    pb_c_init: float = 1.25  # pUCT c1
    pb_c_base: float = 19652.0  # pUCT c2
    root_selection: str = "mctx"  # mctx | muzero_general (random first root visit, as its select_child)
    qtransform: str = "parent_siblings"  # parent_siblings (mctx) | tree_minmax | tree_minmax_root
    gumbel_scale: float = 1.0  # search=gumbel: scale of the root Gumbel noise in self-play
    gumbel_considered_actions: int = 16  # search=gumbel: actions sequential halving starts with
    temperatures: list[float] | None = None  # visit-count temperatures, switched at...
    temperature_fractions: list[float] | None = None  # ...these fractions of `steps`
    # Network.
    network: str = "fc"  # fc (muzero-general's fully connected model) | resnet (its residual one)
    encoding_size: int | None = None  # hidden-state size
    support_size: int | None = None  # value/reward atoms are -S..S
    representation_layers: list[int] | None = None
    dynamics_layers: list[int] | None = None
    reward_layers: list[int] | None = None
    value_layers: list[int] | None = None
    policy_layers: list[int] | None = None
    # network=resnet only (defaults: muzero-general's TicTacToe resnet, BatchNorm off).
    resnet_blocks: int = 1  # residual blocks in each of representation, dynamics, prediction
    resnet_channels: int = 16  # channels of the hidden state planes
    resnet_reduced_channels: int = 16  # 1x1-conv channels before the reward/value/policy heads
    resnet_head_layers: list[int] = field(default_factory=lambda: [8])  # heads' hidden layers
    resnet_batch_norm: bool = False  # muzero-general's BatchNorm after each 3x3 convolution
    # How dynamics sees the action: scalar (muzero-general: a plane of action / A) | onehot (a
    # plane with 1 on the action's cell, as the MuZero paper encodes board moves; tictactoe only)
    resnet_action_plane: str = "scalar"
    # Training.
    batch_size: int | None = None  # positions per train step
    lr_init: float | None = None  # learning rate at step 0
    lr_decay_rate: float | None = None  # lr = lr_init * rate ** (step / lr_decay_steps)
    lr_decay_steps: int | None = None
    weight_decay: float = 1e-4  # coupled L2, as torch Adam(weight_decay)
    value_loss_weight: float | None = None  # 0.25 for TicTacToe
    buffer_size: int | None = None  # replay capacity in games
    num_unroll_steps: int | None = None  # K
    td_steps: int | None = None  # n of the n-step value target
    per_alpha: float = 0.5  # prioritised replay exponent
    # Off-policy targets (the paper's method).
    extension_simulations: int | None = None  # budget per extra search at a short path's leaf
    offpolicy: bool | None = None  # build the simulated targets (None: iff gamma or delta > 0)
    offpolicy_bootstrap: str = "tree"  # tree | network: value used at the end of a greedy path
    offpolicy_clone: str = "before"  # before (s_t) | after (s_t+1: the paper's Algorithm 2, off by one)
    offpolicy_end: str = "absorb"  # absorb (targets end with the clone) | continue (ignore done: Algorithm 2)
    offpolicy_path: str = "full"  # full (the whole greedy path) | unroll (K steps: Algorithm 2)
    # Evaluation.
    eval_every: int | None = None  # train steps between evaluations
    eval_episodes: int | None = None  # test games per seed and evaluation
    eval_noise: bool = True  # root noise in test games, as muzero-general does
    opponent: str | None = None  # 2-player test opponent: expert random minimax (tictactoe) ply1..ply4
    eval_second: bool = False  # two-player envs: also eval_episodes test games with MuZero second
    checkpoint_every: int = 5000  # train steps between checkpoints (and one at the end)
    devices: int = 0  # devices to shard the seed/variant axis over (0 = all visible)
    cpu_devices: int = 0  # single-threaded CPU devices for the runs (0 = auto, 1 = XLA's one)

    # Filled by resolve(): not user keys.
    _resolved: bool = field(default=False, repr=False)


PRESETS: dict[str, dict] = {
    "cartpole": dict(
        steps=25000, num_envs=2, train_ratio=1.5, num_simulations=50, discount=0.997,
        dirichlet_alpha=0.25, temperatures=[1.0, 0.5, 0.25], temperature_fractions=[0.5, 0.75],
        encoding_size=8, support_size=10, representation_layers=[], dynamics_layers=[16],
        reward_layers=[16], value_layers=[16], policy_layers=[16], batch_size=128,
        lr_init=0.02, lr_decay_rate=0.9, lr_decay_steps=1000, value_loss_weight=1.0,
        buffer_size=500, num_unroll_steps=10, td_steps=50, eval_episodes=4, opponent="expert",
    ),
    "tictactoe": dict(
        steps=25000, num_envs=4, train_ratio=1.0, num_simulations=25, discount=1.0,
        dirichlet_alpha=0.1, temperatures=[1.0], temperature_fractions=[],
        encoding_size=8, support_size=1, representation_layers=[], dynamics_layers=[16],
        reward_layers=[16], value_layers=[], policy_layers=[], batch_size=64,
        lr_init=0.003, lr_decay_rate=1.0, lr_decay_steps=10000, value_loss_weight=0.25,
        buffer_size=3000, num_unroll_steps=3, td_steps=9, eval_episodes=32, opponent="expert",
    ),
    "minigrid": dict(
        n=6, num_envs=4, train_ratio=1.0, num_simulations=5, discount=0.978,
        dirichlet_alpha=0.25, temperatures=[1.0], temperature_fractions=[],
        encoding_size=5, support_size=10, representation_layers=[16], dynamics_layers=[16],
        reward_layers=[16], value_layers=[16], policy_layers=[16], batch_size=32,
        lr_init=0.0064, lr_decay_rate=1.0, lr_decay_steps=1000, value_loss_weight=1.0,
        buffer_size=5000, num_unroll_steps=7, td_steps=7, eval_episodes=16, opponent="expert",
    ),
}
# Library envs (README "Library environments" lists them). The same game as a paper
# game takes that game's preset; pgx's rewards are +-1 where offzero's TicTacToe gives 20. The
# test opponent of the two-player games is ply2 (win when it can, else block, else random: what
# muzero-general's TicTacToe and Connect4 experts do).
PRESETS["pgx:tic_tac_toe"] = dict(PRESETS["tictactoe"], opponent="ply2")
PRESETS["gymnax:CartPole-v1"] = dict(PRESETS["cartpole"])
del PRESETS["gymnax:CartPole-v1"]["opponent"]
# Connect Four: muzero-general's games/connect4.py for the game and the network (max_moves 42,
# discount 1, root_dirichlet_alpha 0.3, support_size 10, encoding_size 32, fc layers
# [] [64] [64] [] [], value_loss_weight 0.25, num_unroll_steps = td_steps = 42, temperature 1);
# the paper's TicTacToe run for the budget and optimiser (25k steps, 4 games, train_ratio 1,
# batch 64, Adam lr 0.003, buffer 3000 games, 32 test games); 50 simulations where muzero-general
# uses 200 (a quarter, for the CPU).
PRESETS["pgx:connect_four"] = dict(
    steps=25000, num_envs=4, train_ratio=1.0, num_simulations=50, discount=1.0,
    dirichlet_alpha=0.3, temperatures=[1.0], temperature_fractions=[],
    encoding_size=32, support_size=10, representation_layers=[], dynamics_layers=[64],
    reward_layers=[64], value_layers=[], policy_layers=[], batch_size=64,
    lr_init=0.003, lr_decay_rate=1.0, lr_decay_steps=10000, value_loss_weight=0.25,
    buffer_size=3000, num_unroll_steps=42, td_steps=42, eval_episodes=32, opponent="ply2",
)
# navix's Empty rooms are the paper's MiniGrid with walls around it and MiniGrid's own seven
# egocentric actions: the paper's MiniGrid preset (15k steps, its n <= 4 budget), with 500 games
# of replay (navix's episodes run to 100 steps, 16x the paper's 6x6 grid's 12).
PRESETS["navix"] = dict(PRESETS["minigrid"], steps=15000, buffer_size=500)
del PRESETS["navix"]["n"], PRESETS["navix"]["opponent"]
PRESETS["pgx"] = PRESETS["pgx:connect_four"]  # a pgx game without a preset of its own
PRESETS["gymnax"] = PRESETS["gymnax:CartPole-v1"]  # a gymnax env without one


# Keys of MuZero's pUCT search only (search=gumbel has its own root noise and Q transform).
MUZERO_SEARCH_KEYS = ("qtransform", "root_selection", "pb_c_init", "pb_c_base", "dirichlet_fraction")

RESNET_KEYS = ("resnet_blocks", "resnet_channels", "resnet_reduced_channels", "resnet_head_layers",
               "resnet_batch_norm", "resnet_action_plane")


class ConfigError(ValueError):
    """A user-facing configuration error (one line, names the key and the allowed values)."""


def user_keys() -> list[str]:
    return [f.name for f in dataclasses.fields(Config) if not f.name.startswith("_")]


def check_env_name(env: str) -> None:
    """:class:`ConfigError` unless ``env`` is a paper game or a library env whose library is
    installed (``offzero.envs.adapters.validate``: nothing is imported)."""
    if env in ENVS:
        return
    from offzero.envs.adapters import validate

    try:
        validate(env)
    except ValueError as err:
        raise ConfigError(str(err)) from None


def game_of(env: str) -> str:
    """The paper game closest to ``env`` (``CLOSEST_GAME``; a paper game is its own)."""
    return env if env in ENVS else CLOSEST_GAME.get(env, CLOSEST_GAME.get(env.partition(":")[0], env))


def preset_of(env: str) -> dict:
    """The preset of ``env``: its own, else its library's (``PRESETS``)."""
    return PRESETS[env] if env in PRESETS else PRESETS[env.partition(":")[0]]


def num_players_of(env: str) -> int:
    """Players of env ``env`` (2 for tictactoe and pgx's two-player games), without making it."""
    if env in ENVS:
        return 2 if env == "tictactoe" else 1
    from offzero.envs.adapters import num_players

    return num_players(env)


def env_slug(env: str) -> str:
    """``env`` as a part of a path: ``pgx:connect_four`` -> ``pgx-connect_four``."""
    return env.replace(":", "-")


def resolve(cfg: Config) -> Config:
    """Fills every ``None`` from the game's preset and validates; raises :class:`ConfigError`."""
    check_env_name(cfg.env)
    if cfg.env != "minigrid" and cfg.n is not None:
        raise ConfigError(f"n applies only to env=minigrid, not env={cfg.env}")
    values = dataclasses.asdict(cfg)
    for key, value in preset_of(cfg.env).items():
        if values.get(key) is None:
            values[key] = value
    if cfg.env == "minigrid" and values["steps"] is None:
        values["steps"] = 15000 if values["n"] <= 4 else 20000
    if values["extension_simulations"] is None:
        values["extension_simulations"] = values["num_simulations"]
    if values["eval_every"] is None:  # at least 50 evaluation points per run
        values["eval_every"] = max(1, values["steps"] // 50)
    for key in ("temperatures", "temperature_fractions", "representation_layers",
                "dynamics_layers", "reward_layers", "value_layers", "policy_layers",
                "resnet_head_layers"):
        values[key] = list(values[key])
    values["_resolved"] = True
    out = Config(**values)
    _validate(out)
    return out


def _check(ok: bool, message: str) -> None:
    if not ok:
        raise ConfigError(message)


def _validate_env(c: Config) -> None:
    """The keys whose allowed values depend on the env: opponent, eval_second, network."""
    players = num_players_of(c.env)
    allowed = (OPPONENTS if c.env == "tictactoe" else ("random",)) + PLY_OPPONENTS
    if players == 2:
        _check(c.opponent in allowed,
               f"opponent={c.opponent!r} is unknown for env={c.env}; allowed: {', '.join(allowed)}")
    else:  # not used by one-player envs; the paper's games keep the value they always had
        _check(c.opponent is None or c.opponent in OPPONENTS + PLY_OPPONENTS,
               f"opponent={c.opponent!r} is unknown; allowed: {', '.join(OPPONENTS + PLY_OPPONENTS)}")
    _check(not c.eval_second or players == 2,
           f"eval_second=true needs a two-player env (tictactoe, a two-player pgx game), not env={c.env}")
    _check(c.network == "fc" or c.env in ENVS,
           f"network={c.network} reads observations as [C, H, W] planes (offzero's envs); library "
           f"envs such as env={c.env} give [H, W, C]: use network=fc")


def _validate(c: Config) -> None:
    _validate_env(c)
    _check(c.variant in VARIANTS, f"variant={c.variant!r} is unknown; allowed: {', '.join(VARIANTS)}")
    if c.env == "minigrid":
        _check(c.n >= 2, f"n={c.n} is out of range; allowed: an integer >= 2")
    explicit = [w is not None for w in (c.alpha, c.beta, c.gamma, c.delta)]
    _check(
        not (c.variant == "decay_vp" and game_of(c.env) != "cartpole" and not any(explicit)),
        f"variant=decay_vp is defined for env=cartpole only (the paper); for env={c.env} "
        "give alpha= beta= gamma= delta= or choose one of "
        + ", ".join(v for v in VARIANTS if v != "decay_vp"),
    )
    for key in ("alpha", "beta", "gamma", "delta"):
        w = getattr(c, key)
        _check(w is None or w >= 0, f"{key}={w} is out of range; allowed: a number >= 0")
    for key in ("seeds", "steps", "num_envs", "num_simulations", "encoding_size", "support_size",
                "batch_size", "buffer_size", "num_unroll_steps", "td_steps", "eval_every",
                "eval_episodes", "lr_decay_steps", "extension_simulations", "checkpoint_every"):
        _check(getattr(c, key) >= 1, f"{key}={getattr(c, key)} is out of range; allowed: >= 1")
    _check(c.seed >= 0, f"seed={c.seed} is out of range; allowed: >= 0")
    _check(c.actor_lag >= 0, f"actor_lag={c.actor_lag} is out of range; allowed: >= 0 (0 = current)")
    _check(c.devices >= 0, f"devices={c.devices} is out of range; allowed: >= 0 (0 = all)")
    _check(c.cpu_devices >= 0,
           f"cpu_devices={c.cpu_devices} is out of range; allowed: >= 0 (0 = auto, 1 = off)")
    for key in ("lr_init", "train_ratio", "lr_decay_rate", "value_loss_weight"):
        _check(getattr(c, key) > 0, f"{key}={getattr(c, key)} is out of range; allowed: > 0")
    _check(0 < c.discount <= 1, f"discount={c.discount} is out of range; allowed: (0, 1]")
    _check(c.weight_decay >= 0, f"weight_decay={c.weight_decay} is out of range; allowed: >= 0")
    _check(0 <= c.dirichlet_fraction <= 1,
           f"dirichlet_fraction={c.dirichlet_fraction} is out of range; allowed: [0, 1]")
    _check(c.dirichlet_alpha > 0, f"dirichlet_alpha={c.dirichlet_alpha} is out of range; allowed: > 0")
    _check(0 <= c.per_alpha <= 1, f"per_alpha={c.per_alpha} is out of range; allowed: [0, 1]")
    _check(c.network in ("fc", "resnet"),
           f"network={c.network!r} is unknown; allowed: fc, resnet")
    if c.network != "resnet":
        defaults = Config()
        for key in RESNET_KEYS:
            _check(getattr(c, key) == getattr(defaults, key),
                   f"{key}={getattr(c, key)} applies only to network=resnet, not network={c.network}")
    _check(c.resnet_action_plane in ("scalar", "onehot"),
           f"resnet_action_plane={c.resnet_action_plane!r} is unknown; allowed: scalar, onehot")
    _check(c.resnet_action_plane == "scalar" or c.env == "tictactoe",
           f"resnet_action_plane=onehot needs one action per board cell (env=tictactoe), not env={c.env}")
    for key in ("resnet_blocks", "resnet_channels", "resnet_reduced_channels"):
        _check(getattr(c, key) >= 1, f"{key}={getattr(c, key)} is out of range; allowed: >= 1")
    _check(c.search in SEARCHES,
           f"search={c.search!r} is unknown; allowed: {', '.join(SEARCHES)}")
    if c.search != "muzero":
        defaults = Config()
        for key in MUZERO_SEARCH_KEYS:
            _check(getattr(c, key) == getattr(defaults, key),
                   f"{key}={getattr(c, key)} applies only to search=muzero, not search={c.search}")
    _check(c.gumbel_scale >= 0, f"gumbel_scale={c.gumbel_scale} is out of range; allowed: >= 0")
    _check(c.gumbel_considered_actions >= 2, f"gumbel_considered_actions="
           f"{c.gumbel_considered_actions} is out of range; allowed: >= 2")
    _check(c.qtransform in QTRANSFORMS,
           f"qtransform={c.qtransform!r} is unknown; allowed: {', '.join(QTRANSFORMS)}")
    _check(c.root_selection in ("mctx", "muzero_general"),
           f"root_selection={c.root_selection!r} is unknown; allowed: mctx, muzero_general")
    _check(c.offpolicy_bootstrap in ("tree", "network"),
           f"offpolicy_bootstrap={c.offpolicy_bootstrap!r} is unknown; allowed: tree, network")
    _check(c.offpolicy_clone in ("before", "after"),
           f"offpolicy_clone={c.offpolicy_clone!r} is unknown; allowed: before, after")
    _check(c.offpolicy_path in ("full", "unroll"),
           f"offpolicy_path={c.offpolicy_path!r} is unknown; allowed: full, unroll")
    _check(c.offpolicy_end in ("absorb", "continue"),
           f"offpolicy_end={c.offpolicy_end!r} is unknown; allowed: absorb, continue")
    _check(len(c.temperatures) == len(c.temperature_fractions) + 1,
           "temperatures needs exactly one more entry than temperature_fractions")
    _check(all(t >= 0 for t in c.temperatures), "temperatures must be >= 0")
    upm = c.train_ratio * c.num_envs
    _check(abs(upm - round(upm)) < 1e-9 and round(upm) >= 1,
           f"train_ratio*num_envs={upm:g} must be a whole number >= 1 (train steps per move)")


def updates_per_move(c: Config) -> int:
    """Train steps after each lock-step move of the ``num_envs`` environments."""
    return int(round(c.train_ratio * c.num_envs))


def base_weights(c: Config) -> tuple[float, float, float, float]:
    """(alpha, beta, gamma, delta) before any decay: the explicit keys, else the variant's."""
    default = VARIANT_WEIGHTS[c.variant]
    given = (c.alpha, c.beta, c.gamma, c.delta)
    return tuple(float(d if g is None else g) for g, d in zip(given, default, strict=True))


def decays(c: Config) -> tuple[bool, bool]:
    """Whether gamma and delta follow the game's piecewise-constant decay (the paper's Table 2)."""
    return c.variant in ("decay", "decay_vp"), c.variant == "decay_vp"
