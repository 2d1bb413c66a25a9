"""A sweep spec (TOML) -> typed frozen dataclasses and its trials, all checked up front.

The spec names a base config file, the seeds, the session every trial runs and the
variants, each a set of ``section.key = value`` overrides of the config (docs/sweep.md)::

    base = "paper-position.toml"     # relative to the spec; omitted: the defaults
    seeds = [1, 2, 3, 4, 5]
    [session]
    steps = 1500
    evaluate_targets = 200           # 0: no evaluation
    [overrides]                      # every variant
    "record.frames" = "none"
    [variants.paper]                 # no overrides: the base config
    [variants.babbling]
    "network.init_targets" = 30

``load_spec`` builds every trial's complete config (base, then [overrides], then the
variant's, then the trial's seed and the session's steps) and validates it exactly as
``softarm train --config`` would, before anything runs: a bad key, type or range is
one ConfigError line naming the spec, the variant and the key. Blocks on reading files.
"""

from __future__ import annotations

import copy
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from softarm_cli.config import (
    build_table,
    config_from_dict,
    dump_toml,
    field_spec as _f,
    read_toml,
    set_key,
)
from softarm_cli.errors import ConfigError

# Variant names become file names: letters, digits and . _ + - only.
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+-]{0,63}$")
_TOP_KEYS = ("base", "seeds", "out_dir", "retries", "session", "overrides", "variants", "only")
# The trial's own keys: the spec's seeds and session set them.
_TRIAL_KEYS = ("run.seed", "run.steps")


@dataclass(frozen=True)
class SessionSpec:
    """What every trial runs: train, then optionally evaluate and the one-hour pause."""

    steps: int = _f(1500, "learning steps of each trial's `softarm train`", 1, 10_000_000)
    evaluate_targets: int = _f(0, "then `softarm evaluate` with this many fresh targets "
                               "(0: no evaluation)", 0, 1_000_000)
    evaluate_seed: int = _f(12345, "seed of the evaluation's targets (the same for every trial)",
                            0)
    evaluate_start: str = _f("target", "posture before each evaluation coarse move",
                             choices=("target", "random"))
    evaluate_warm_up: int = _f(0, "evaluation targets reached first and not counted", 0,
                               1_000_000)
    pause_at_step: int = _f(0, "then `softarm train --resume RUN --at-step N --rest-s S`: the "
                            "paper's pause, from the snapshot before step N (0: no pause)", 0,
                            10_000_000)
    pause_rest_s: float = _f(3600.0, "the pause's rest, s (3600: the paper's hour)", 0.0,
                             7 * 24 * 3600.0)
    pause_steps: int = _f(100, "learning steps the paused run makes after its rest", 1,
                          10_000_000)


@dataclass(frozen=True)
class Variant:
    name: str
    overrides: tuple[tuple[str, Any], ...]  # ("section.key", value), in the spec's order


@dataclass(frozen=True)
class Trial:
    """One variant with one seed: its complete config (TOML text) and its recordings'
    names, ``<variant>-seed<seed>[-evaluate|-pause].mcap`` in the sweep folder."""

    variant: str
    seed: int
    config_toml: str
    session: SessionSpec
    spec: str  # the spec file, for the recordings' run information

    @property
    def name(self) -> str:
        return f"{self.variant}-seed{self.seed}"

    def stages(self) -> tuple[str, ...]:
        """The recordings the trial makes, in order: train, [evaluate], [pause]."""
        return (("train",) + (("evaluate",) if self.session.evaluate_targets else ())
                + (("pause",) if self.session.pause_at_step else ()))

    def recording(self, folder: Path, stage: str = "train") -> Path:
        return Path(folder) / (self.name + ("" if stage == "train" else f"-{stage}") + ".mcap")


@dataclass(frozen=True)
class SweepSpec:
    path: Path
    base: Path | None
    seeds: tuple[int, ...]
    session: SessionSpec
    overrides: tuple[tuple[str, Any], ...]
    variants: tuple[Variant, ...]
    out_dir: Path  # default folder of the recordings (--out wins)
    retries: int  # Dask re-runs a trial whose task raised this many times

    def trials(self) -> list[Trial]:
        """Every (variant, seed), variants in the spec's order; configs built and checked
        (ConfigError with one line when one is invalid). Blocks on reading the base."""
        base = read_toml(self.base, "base config") if self.base is not None else {}
        out = []
        for v in self.variants:
            for seed in self.seeds:
                data = copy.deepcopy(base)
                where = f"{self.path}: variant {v.name!r}"
                for key, value in self.overrides + v.overrides:
                    set_key(data, key.split("."), value, f"{where}: {key}")
                set_key(data, ["run", "seed"], seed, where)
                set_key(data, ["run", "steps"], self.session.steps, where)
                cfg = config_from_dict(data, where)
                self._check_pause(cfg, where)
                out.append(Trial(v.name, seed, dump_toml(cfg), self.session, str(self.path)))
        return out

    def _check_pause(self, cfg, where: str) -> None:
        s = self.session
        if not s.pause_at_step:
            return
        if s.pause_at_step >= s.steps or s.pause_at_step % cfg.run.snapshot_every:
            raise ConfigError(f"{where}: session.pause_at_step = {s.pause_at_step} needs a "
                              f"network snapshot before it: allowed a multiple of "
                              f"run.snapshot_every ({cfg.run.snapshot_every}) below "
                              f"session.steps ({s.steps})")


def _flatten(table: dict, where: str, prefix: str = "") -> list[tuple[str, Any]]:
    """``network.neurons = 50`` (a nested table) and ``"network.neurons" = 50`` (one
    quoted key) both become ("network.neurons", 50)."""
    out = []
    for key, value in table.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out += _flatten(value, where, name + ".")
        else:
            if len(name.split(".")) < 2 or not all(name.split(".")):
                raise ConfigError(f"{where}: {name!r} is not a config key; write "
                                  "section.key = value, e.g. \"network.neurons\" = 50")
            if name in _TRIAL_KEYS:
                raise ConfigError(f"{where}: {name} is set by the sweep (seeds, "
                                  "session.steps); remove it from the overrides")
            out.append((name, value))
    return out


# What `softarm sweep SPEC --set KEY=VALUE` may change: a pilot of a spec (fewer seeds,
# fewer steps, some of its rows: only), never what a variant is, which is what the spec
# compares.
_SETTABLE = ("seeds", "retries", "out_dir", "only", "session.")


def load_spec(path: str | Path, changes: tuple[str, ...] | list[str] = ()) -> SweepSpec:
    """Read and check a sweep spec, and every trial's config (blocks on reading).
    ``changes``: ``KEY=VALUE`` (TOML values) replacing the spec's ``seeds``,
    ``retries``, ``out_dir`` or a ``session.KEY``, checked like the spec's own, or
    ``only`` (a list of the spec's variant names: run those rows alone, into the same
    folder and recordings as the whole spec): a pilot of the same variants, e.g.
    ``seeds=[1]``, ``session.steps=400``, ``only=["table"]``. Raises
    ConfigError with one line naming the spec and what is wrong."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"{path}: is a folder; give a sweep spec (.toml)")
    data = read_toml(path, "sweep spec")
    for item in changes:
        _change(data, item)
    for key in data:
        if key not in _TOP_KEYS:
            raise ConfigError(f"{path}: unknown key {key!r}; allowed: {', '.join(_TOP_KEYS)}")
    base = data.get("base")
    if base is not None and (not isinstance(base, str) or not base):
        raise ConfigError(f"{path}: base: expected the path of a config file, got {base!r}")
    base_path = None if base is None else (path.parent / base)
    if base_path is not None and not base_path.is_file():
        raise ConfigError(f"{path}: base: {base_path} is not a file")
    seeds = data.get("seeds")
    if (not isinstance(seeds, list) or not seeds
            or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds)):
        raise ConfigError(f"{path}: seeds: expected a list of one or more integers >= 0, "
                          f"got {seeds!r}")
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"{path}: seeds: {seeds} repeats a seed")
    for key in ("session", "overrides", "variants"):
        if not isinstance(data.get(key, {}), dict):
            raise ConfigError(f"{path}: {key}: expected a table [{key}]")
    session = build_table(SessionSpec, data.get("session", {}), "session.", str(path))
    overrides = tuple(_flatten(data.get("overrides", {}), f"{path}: [overrides]"))
    variants_data = data.get("variants", {})
    if not variants_data:
        raise ConfigError(f"{path}: no variants; add at least one table [variants.NAME]")
    variants = []
    for name, table in variants_data.items():
        if not _NAME.match(name):
            raise ConfigError(f"{path}: variant name {name!r}: allowed letters, digits and "
                              ". _ + - (it names the recordings), up to 64 characters")
        if not isinstance(table, dict):
            raise ConfigError(f"{path}: variants.{name}: expected a table of section.key = value")
        variants.append(Variant(name, tuple(_flatten(table, f"{path}: variant {name!r}"))))
    only = data.get("only")
    if only is not None:
        names = [v.name for v in variants]
        if (not isinstance(only, list) or not only or not all(isinstance(n, str) for n in only)
                or len(set(only)) != len(only)):
            raise ConfigError(f"{path}: only: expected a list of variant names, got {only!r}")
        unknown = [n for n in only if n not in names]
        if unknown:
            raise ConfigError(f"{path}: only: no variant {unknown[0]!r}; allowed: "
                              f"{', '.join(names)}")
        variants = [v for v in variants if v.name in only]
    out_dir = data.get("out_dir", f"recordings/sweep-{path.stem}")
    if not isinstance(out_dir, str) or not out_dir:
        raise ConfigError(f"{path}: out_dir: expected a folder name, got {out_dir!r}")
    retries = data.get("retries", 1)
    if isinstance(retries, bool) or not isinstance(retries, int) or not 0 <= retries <= 10:
        raise ConfigError(f"{path}: retries: {retries!r}: allowed an integer 0 .. 10")
    spec = SweepSpec(path, base_path, tuple(seeds), session, overrides, tuple(variants),
                     Path(out_dir), retries)
    spec.trials()  # every trial's config is checked before anything runs
    return spec


def _change(data: dict, item: str) -> None:
    """One ``--set KEY=VALUE`` of the spec itself, in place (see ``_SETTABLE``)."""
    key, sep, raw = item.partition("=")
    key = key.strip()
    if not sep or not (key in _SETTABLE or (key.startswith("session.") and len(key) > 8)):
        raise ConfigError(f"--set {item!r}: a spec takes KEY=VALUE with KEY seeds, retries, "
                          "out_dir, only or session.KEY (e.g. seeds=[1], session.steps=400, "
                          "only=[\"NAME\"]); a trial's config keys belong in the spec's "
                          "[overrides]")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()  # a bare word is a string: out_dir=pilots
    if key.startswith("session."):
        session = data.setdefault("session", {})
        if isinstance(session, dict):
            session[key.split(".", 1)[1]] = value
        return
    data[key] = value
