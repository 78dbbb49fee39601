"""Benchmarks: ``python experiments/bench.py [SECTION ...] [key=value ...] [--quick]``.

Sections: envs, search, train, profile, run, evals, pool, peers (each one module of
experiments/bench_sections/, whose docstring says what it measures and how it counts). Each
writes its own key of the JSON file ``out`` (other keys are kept). No section, or ``all``: every
section in that order, each in a fresh process (envs sets the number of XLA host devices, which
must not leak into the others, and each section's peak RSS is its own); so are several named
sections. ``--quick`` (or
``quick=true``) makes every section short. A section's keys are named after it
(``train_seeds=1,10``); a key of a section that is not run is an error.

    python experiments/bench.py --quick out=quick.json
    python experiments/bench.py train train_games=cartpole train_seeds=1,10 train_cpu_devices=2
    python experiments/bench.py pool pool_files=a.json,b.json out=pooled.json
"""

from __future__ import annotations

import importlib
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench_sections, also under runpy

from bench_sections.common import CommonKeys  # noqa: E402
from offzero.cli import fields_of, guarded, help_text, parse, wants_help  # noqa: E402
from offzero.config import ConfigError  # noqa: E402

SECTIONS = ("envs", "search", "train", "profile", "run", "evals", "pool", "peers")
MODULES = {name: importlib.import_module(f"bench_sections.{name}") for name in SECTIONS}


def usage() -> str:
    listed = "\n".join(f"  {name:<8} {MODULES[name].ABOUT}" for name in SECTIONS)
    return f"{__doc__.strip()}\n\nSections:\n{listed}"


def split_sections(argv: list[str]) -> tuple[list[str], list[str]]:
    """``(sections, key=value arguments)`` of ``argv``: no section (or ``all``) means every one,
    ``--quick`` is ``quick=true``; a word that names no section is a :class:`ConfigError`."""
    names, rest = [], []
    for arg in argv:
        if arg == "--quick":
            rest.append("quick=true")
        elif "=" in arg:
            rest.append(arg)
        elif arg.startswith("--"):
            raise ConfigError(f"'{arg}': keys are key=value, named after their section (out=FILE, "
                              "train_seeds=1,10, ...); --quick is the one flag (see --help)")
        elif arg == "all":
            names.extend(SECTIONS)
        elif arg in SECTIONS:
            names.append(arg)
        else:
            raise ConfigError(f"unknown section '{arg}'; sections: {', '.join(SECTIONS)} (or "
                              "none for all); keys are key=value (see --help)")
    names = list(dict.fromkeys(names)) or list(SECTIONS)
    return names, rest


def section_of(name: str) -> str | None:
    """The section whose key ``name`` is (``None``: a common key or no key at all)."""
    return next((s for s in SECTIONS if name in {f.name for f in fields_of(MODULES[s].Keys)}),
                None)


def parse_args(argv: list[str]) -> tuple[list[str], CommonKeys, dict[str, object]]:
    """``(sections, common keys, {section: its keys})``, every value typed and checked, or a
    one-line :class:`ConfigError`; nothing here loads JAX."""
    names, rest = split_sections(argv)
    for arg in rest:
        owner = section_of(arg.partition("=")[0])
        if owner is not None and owner not in names:
            raise ConfigError(f"{arg.partition('=')[0]} is a key of section {owner}, which this "
                              f"command does not run ({', '.join(names)})")
    _, common, *keys = parse(rest, CommonKeys, *(MODULES[n].Keys for n in names), config=False)
    by_section = dict(zip(names, keys, strict=True))
    for name, section_keys in by_section.items():
        if hasattr(MODULES[name], "check"):
            MODULES[name].check(section_keys)
    return names, common, by_section


def _in_fresh_processes(names: list[str], rest: list[str]) -> int:
    """Each section of ``names`` in its own process, with its own and the common keys; the
    sections after a failed one still run, and the exit status says whether any failed."""
    failed = []
    for name in names:
        mine = [a for a in rest if section_of(a.partition("=")[0]) in (None, name)]
        print(f"\n===== {name} =====", flush=True)
        t0 = time.perf_counter()
        code = subprocess.run([sys.executable, __file__, name, *mine]).returncode
        said = "done" if code == 0 else f"failed (exit {code})"
        print(f"===== {name} {said} in {time.perf_counter() - t0:.1f} s =====", flush=True)
        if code != 0:
            failed.append(name)
    if failed:
        print(f"failed sections: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


def _main(argv: list[str]) -> int:
    names, common, by_section = parse_args(argv)
    if len(names) > 1:
        return _in_fresh_processes(names, split_sections(argv)[1])
    return MODULES[names[0]].main(by_section[names[0]], common)


def help_page() -> str:
    """``--help``: the usage, then the common keys and each section's keys under its name (each
    block from :func:`offzero.cli.help_text`, its heading replaced: a section named like one of
    Config's groups, search, is not that group)."""
    parts = [help_text(usage(), CommonKeys).replace("bench keys (this script):",
                                                    "bench keys (every section):")]
    for name in SECTIONS:
        block = help_text("", MODULES[name].Keys).strip("\n").splitlines()
        parts.append("\n".join([f"{name} keys (section {name}):", *block[1:]]))
    return "\n\n".join(parts)


def main(argv: list[str]) -> int:
    if wants_help(argv):
        print(help_page())
        return 0
    return guarded(lambda: _main(argv))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
