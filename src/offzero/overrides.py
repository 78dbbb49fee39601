"""``key=value`` overrides onto :class:`offzero.config.Config`, typed and validated by OmegaConf.

OmegaConf's structured configs check every key against the dataclass and every value against
the field's type, so ``steps=abc`` or ``stpes=10`` fail with the key named; our own range checks
(:func:`offzero.config.resolve`) run afterwards. Every failure is a :class:`ConfigError` with a
one-line message.
"""

from __future__ import annotations

import dataclasses

from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from offzero.config import Config, ConfigError, resolve, user_keys
from offzero.tblog import check_installed


def parse_overrides(args: list[str], extra_keys: dict[str, object] | None = None):
    """Parses ``["env=cartpole", "seeds=4", ...]`` into ``(Config, extras)``.

    ``extra_keys`` maps runner-only keys (e.g. ``out``, ``resume``) to their defaults; their
    values are returned in ``extras``, type-converted like the default.
    """
    extra_keys = dict(extra_keys or {})
    allowed = user_keys()
    dotlist, extras = [], dict(extra_keys)
    for arg in args:
        if "=" not in arg:
            raise ConfigError(f"'{arg}' has no value; write key=value (keys: see --help)")
        key, value = arg.split("=", 1)
        if key in extra_keys:
            extras[key] = convert_value(key, value, extra_keys[key])
        elif key in allowed:
            dotlist.append(f"{key}={value}")
        else:
            raise ConfigError(
                f"unknown key '{key}'; allowed: {', '.join(allowed + list(extra_keys))}")
    schema = OmegaConf.structured(Config)
    try:
        merged = OmegaConf.merge(schema, OmegaConf.from_dotlist(dotlist))
        cfg = OmegaConf.to_object(merged)
    except OmegaConfBaseException as err:
        raise ConfigError(_one_line(err)) from None
    cfg = resolve(cfg)
    if cfg.tensorboard:  # before anything is written: the writer is an optional extra
        check_installed()
    return cfg, extras


def convert_value(key: str, value: str, default: object):
    """``value`` typed like ``default`` (bool, int or str), or a one-line :class:`ConfigError`."""
    if isinstance(default, bool):
        if value.lower() in ("true", "1", "yes"):
            return True
        if value.lower() in ("false", "0", "no"):
            return False
        raise ConfigError(f"{key}={value!r} is not a boolean; allowed: true, false")
    if isinstance(default, int):
        try:
            return int(value)
        except ValueError:
            raise ConfigError(f"{key}={value!r} is not an integer") from None
    return value if value != "" else default


def _one_line(err: OmegaConfBaseException) -> str:
    key = getattr(err, "full_key", None) or getattr(err, "key", None)
    msg = str(err).splitlines()[0]
    if key:
        field = {f.name: f for f in dataclasses.fields(Config)}.get(str(key))
        kind = f" (expected {field.type})" if field is not None else ""
        return f"{key}: {msg}{kind}"
    return msg


def config_to_dict(cfg: Config) -> dict:
    return {k: v for k, v in dataclasses.asdict(cfg).items() if not k.startswith("_")}
