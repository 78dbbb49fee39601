"""offzero.tracecache: a run that writes the traced call, one that reads it back and one that
traces as before give the same numbers; the key follows the config; a bad file is replaced."""

import csv

import jax
import jax.numpy as jnp
import pytest

from offzero import tracecache
from offzero.config import Config, config_to_dict, resolve

pytest.importorskip("flatbuffers", reason="jax.export's serialiser, a core dependency")

TINY = dict(env="minigrid", n=3, steps=40, eval_every=20, eval_episodes=4, num_envs=2,
            buffer_size=40, batch_size=8, variant="m0offv", seeds=1)


def _rows(path):
    with open(path, newline="") as fh:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(fh)]


def test_the_cached_call_gives_the_numbers_of_the_traced_one(tmp_path, monkeypatch):
    from offzero.experiment import run_experiment

    cfg = resolve(Config(**TINY))
    folder = tmp_path / "traced"
    monkeypatch.setattr(tracecache, "cache_directory", lambda: folder)
    monkeypatch.setattr(tracecache, "usable", lambda: True)
    run_experiment(cfg, tmp_path / "writes")
    written = sorted(folder.iterdir())
    assert len(written) == 2  # the training call and the test games
    stamps = [path.stat().st_mtime_ns for path in written]

    def no_tracing(*args, **kwargs):
        raise AssertionError("a cached call was traced again")

    with monkeypatch.context() as m:
        m.setattr(jax.export, "export", no_tracing)
        run_experiment(cfg, tmp_path / "reads")
    assert [path.stat().st_mtime_ns for path in written] == stamps
    monkeypatch.setattr(tracecache, "usable", lambda: False)
    run_experiment(cfg, tmp_path / "traces")
    traced = _rows(tmp_path / "traces" / "metrics.csv")
    assert len(traced) == 3  # 40 steps: two calls of 20 and the final one
    assert _rows(tmp_path / "writes" / "metrics.csv") == traced
    assert _rows(tmp_path / "reads" / "metrics.csv") == traced


def test_the_key_follows_the_config_and_the_state():
    state = {"a": jax.ShapeDtypeStruct((3,), jnp.float32)}
    base = config_to_dict(resolve(Config(**TINY)))
    other = config_to_dict(resolve(Config(**dict(TINY, num_simulations=7))))
    key = tracecache.key(base, state)
    assert key == tracecache.key(dict(base), state)
    assert key == tracecache.key(dict(base, seed=5, checkpoint_every=7), state)  # host only
    assert key != tracecache.key(other, state)
    assert key != tracecache.key(base, {"a": jax.ShapeDtypeStruct((4,), jnp.float32)})
    assert key != tracecache.key(base, {"a": jax.ShapeDtypeStruct((3,), jnp.int32)})
    assert key != tracecache.key(base, state, program="evaluate")
    assert len(tracecache.source_digest()) == 64


def test_a_file_that_does_not_read_is_traced_again_and_replaced(tmp_path, monkeypatch):
    monkeypatch.setattr(tracecache, "cache_directory", lambda: tmp_path)
    fn = jax.jit(lambda s: (dict(a=s["a"] * 2), {"total": s["a"].sum()}))
    state = {"a": jax.ShapeDtypeStruct((3,), jnp.float32)}
    bad = tmp_path / "k.bin"
    bad.write_bytes(b"not an exported program")
    lowered, adapt = tracecache.lowered_call(fn, (state,), "k", returns_state=True)
    call = adapt(lowered.compile())
    out, metrics = call({"a": jnp.arange(3.0)})
    assert out["a"].tolist() == [0.0, 2.0, 4.0] and float(metrics["total"]) == 3.0
    assert bad.read_bytes() != b"not an exported program"
    jax.export.deserialize(bytearray(bad.read_bytes()))  # now a file that reads


def test_a_file_of_another_state_is_traced_again_and_replaced(tmp_path, monkeypatch):
    monkeypatch.setattr(tracecache, "cache_directory", lambda: tmp_path)
    fn = jax.jit(lambda s: (dict(a=s["a"] + 1), {"total": s["a"].sum()}))
    small = {"a": jax.ShapeDtypeStruct((2,), jnp.float32)}
    big = {"a": jax.ShapeDtypeStruct((5,), jnp.float32)}
    tracecache.lowered_call(fn, (small,), "k", returns_state=True)  # writes k.bin for [2]
    lowered, adapt = tracecache.lowered_call(fn, (big,), "k", returns_state=True)  # stale file
    out, metrics = adapt(lowered.compile())({"a": jnp.zeros(5)})
    assert out["a"].tolist() == [1.0] * 5 and float(metrics["total"]) == 0.0
    exported = jax.export.deserialize(bytearray((tmp_path / "k.bin").read_bytes()))
    assert exported.in_avals[0].shape == (5,)


def test_a_call_that_returns_no_state_takes_several_arguments(tmp_path, monkeypatch):
    monkeypatch.setattr(tracecache, "cache_directory", lambda: tmp_path)
    fn = jax.jit(lambda s, k: {"sum": s["a"].sum() + k})
    args = ({"a": jax.ShapeDtypeStruct((3,), jnp.float32)}, jax.ShapeDtypeStruct((), jnp.float32))
    for _ in range(2):  # the export, then the file read back
        lowered, adapt = tracecache.lowered_call(fn, args, "k")
        out = adapt(lowered.compile())({"a": jnp.arange(3.0)}, jnp.float32(1.0))
        assert float(out["sum"]) == 4.0
    assert [p.name for p in tmp_path.iterdir()] == ["k.bin"]
