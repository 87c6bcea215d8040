"""The env's command-line options, shared by every script that builds an env.

Every flat keyword of :class:`~swarm_env.config.SwarmConfig` (``SwarmConfig.FLAT_FIELDS``) and
every :class:`~swarm_env.config.CourseConfig` field is one option, spelled like the keyword
with dashes (``--n-robots``, ``--dt``, ``--dynamics``, ``--course-seed``, ``--layer-x`` …). An
option left out keeps the env's default: :func:`env_overrides` returns only what was given, so
a script records exactly what its user changed.

>>> parser = argparse.ArgumentParser()
>>> add_env_options(parser)
>>> env_overrides(parser.parse_args(["--n-robots", "12", "--dynamics", "ideal"]))
{'n_robots': 12, 'dynamics': 'ideal'}

``baselines.evaluate``, ``agents.train`` and the benchmarks take their env options from here,
so the learned agents never import the experiment harness.
"""

from __future__ import annotations

import argparse
from dataclasses import fields
from pathlib import Path
from typing import Any

from swarm_env.config import ConfigError, CourseConfig, SwarmConfig

__all__ = ["ENV_OPTIONS", "add_env_options", "check_out", "env_overrides", "leaf_differences",
           "option_name", "parse_flag"]

_COURSE = [f.name for f in fields(CourseConfig) if f.name != "seed"]  # seed is --course-seed
ENV_OPTIONS: tuple[str, ...] = tuple(SwarmConfig.FLAT_FIELDS) + tuple(_COURSE)


def check_out(out: str | Path) -> Path:
    """A command's ``--out`` as a Path; ConfigError naming ``--out`` if it, or a folder it would
    be made in, is a file (every command checks it before anything is built or written)."""
    out = Path(out)
    for where in (out, *out.parents):
        if where.exists():
            if where.is_dir():
                break
            raise ConfigError(f"--out {out} is a file, not a folder" if where == out else
                              f"--out {out}: {where} is a file, not a folder")
    return out


def leaf_differences(old: Any, new: Any, *, absent: Any, sort_keys: bool = False,
                     prefix: str = "") -> list[tuple[str, Any, Any]]:
    """``(dotted key, old value, new value)`` wherever two records differ, descending while
    both sides are dicts (so a value set on one side only is named with both values); a key
    one side lacks reads as ``absent`` there. Keys in first-seen order, or sorted (as
    strings) with ``sort_keys``. The one walker behind every resume and reuse check of a
    recorded config (``agents.train``, ``baselines.evaluate``), whose messages name these."""
    if not (isinstance(old, dict) and isinstance(new, dict)):
        return [] if old == new else [(prefix, old, new)]
    keys = list(dict.fromkeys([*old, *new]))
    if sort_keys:
        keys.sort(key=str)
    found: list[tuple[str, Any, Any]] = []
    for k in keys:
        found += leaf_differences(old.get(k, absent), new.get(k, absent), absent=absent,
                                  sort_keys=sort_keys, prefix=f"{prefix}.{k}" if prefix else str(k))
    return found


def option_name(keyword: str) -> str:
    """``n_robots`` → ``--n-robots``."""
    return "--" + keyword.replace("_", "-")


def _default(name: str) -> Any:
    defaults = SwarmConfig()
    target = SwarmConfig.FLAT_FIELDS[name]
    if target is None:
        return getattr(defaults, name)
    if isinstance(target, tuple):
        return getattr(getattr(defaults, target[0]), target[1])
    return getattr(getattr(defaults, target), name)


def parse_flag(text: str) -> bool:
    """A switch option's value: 1/true/yes/on or 0/false/no/off."""
    value = text.strip().lower()
    if value in ("1", "true", "yes", "on"):
        return True
    if value in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected 1 or 0 (true/false), got {text!r}")


def add_env_options(parser: argparse.ArgumentParser) -> None:
    """Add one option per env keyword to ``parser`` (default None: the env's own value)."""
    group = parser.add_argument_group("environment (defaults: the env's)")
    for name in SwarmConfig.FLAT_FIELDS:
        value = _default(name)
        choices = SwarmConfig.FLAT_CHOICES.get(name)
        if choices is not None:
            group.add_argument(option_name(name), choices=list(choices()), default=None,
                               help=f"default {value}")
            continue
        if isinstance(value, bool):  # e.g. robot_ranges: --robot-ranges 1
            group.add_argument(option_name(name), type=parse_flag, default=None,
                               help=f"default {int(value)} (1 on, 0 off)")
            continue
        if isinstance(value, tuple):  # e.g. gap_widths: one or more numbers
            group.add_argument(option_name(name), type=float, nargs="+", default=None,
                               help=f"default {' '.join(map(str, value))}")
            continue
        kind = int if isinstance(value, int) and not isinstance(value, bool) else float
        group.add_argument(option_name(name), type=kind, default=None, help=f"default {value}")
    defaults = CourseConfig()
    for name in _COURSE:
        value = getattr(defaults, name)
        if isinstance(value, tuple):
            kind = int if value and isinstance(value[0], int) else float
            group.add_argument(option_name(name), type=kind, nargs="+", default=None,
                               help=f"default {' '.join(map(str, value))}")
        else:
            group.add_argument(option_name(name), type=float, default=None,
                               help=f"default {value}")


def env_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The env keywords given on the command line (lists become tuples)."""
    out: dict[str, Any] = {}
    for name in ENV_OPTIONS:
        value = getattr(args, name, None)
        if value is not None:
            out[name] = tuple(value) if isinstance(value, list) else value
    return out
