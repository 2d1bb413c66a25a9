"""The config machinery: TOML -> the typed, frozen dataclasses of config/schema.py (and
a named part's own, ``[controller.settings]``), validated on load; ``--set
section.key=value`` overrides; the migration of older keys; the TOML writer.

``load_config`` reads a file (or the defaults, which are the paper's position
experiment), applies the overrides and validates every key: unknown keys, wrong types
and out-of-range values raise :class:`ConfigError` with one line naming the file, the
key and what is allowed. ``dump_toml`` writes the complete effective configuration
back out; that text loads to an equal configuration. Blocks only on reading a file.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from pathlib import Path
from typing import Any

from softarm_cli.config.schema import Config, RecordConfig, validate_whole
from softarm_cli.errors import ConfigError




_TYPES = {"int": int, "float": float, "bool": bool, "str": str, "list": list}


def _coerce(value: Any, f: dataclasses.Field, where: str) -> Any:
    """Check one value against its field's type and range; return it in canonical form."""
    meta = f.metadata
    if meta.get("ports"):
        return _coerce_ports(value, meta["ports"], where)
    tp = _TYPES[f.type] if isinstance(f.type, str) else f.type
    lo, hi, choices, length = meta.get("min"), meta.get("max"), meta.get("choices"), meta.get("length")

    def scalar(v: Any, want: type, key: str) -> Any:
        if want is bool:
            if not isinstance(v, bool):
                raise ConfigError(f"{key}: expected true or false, got {v!r}")
            return v
        if want is int:
            if isinstance(v, bool) or not isinstance(v, int):
                raise ConfigError(f"{key}: expected an integer, got {v!r}")
        elif want is float:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(f"{key}: expected a number, got {v!r}")
            v = float(v)
            if not math.isfinite(v):
                raise ConfigError(f"{key}: expected a finite number, got {v!r}")
        elif want is str:
            if not isinstance(v, str):
                raise ConfigError(f"{key}: expected a string, got {v!r}")
            if choices and v not in choices:
                raise ConfigError(f"{key}: {v!r} is not allowed; choose one of {', '.join(choices)}")
            return v
        if lo is not None and v < lo or hi is not None and v > hi:
            rng = f"{lo if lo is not None else '-inf'} .. {hi if hi is not None else 'inf'}"
            raise ConfigError(f"{key}: {v!r} is out of range; allowed {rng}")
        return v

    if tp is list:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list of numbers, got {value!r}")
        if length is not None and len(value) != length:
            raise ConfigError(f"{where}: expected {length} values, got {len(value)}")
        return tuple(scalar(v, float, where) for v in value)
    return scalar(value, tp, where)


def _coerce_wrappers(value: Any, source: str, key: str) -> tuple:
    """``arm.wrappers``: a list of tables, each a ``kind`` registered in
    arm/wrappers.py's ARM_WRAPPERS (built in or by entry point) and that kind's
    parameters, checked against its ``Params`` as config keys are. Returns a tuple of
    (kind, Params) pairs; pairs already built pass as they are."""
    from softarm_cli.arm.wrappers import wrapper_class

    if not isinstance(value, (list, tuple)):
        raise ConfigError(f"{source}: {key}: expected a list of tables "
                          f"[{{kind = \"knock-camera\", ...}}], got {value!r}")
    out = []
    for i, entry in enumerate(value):
        where = f"{key}[{i}]"
        if (isinstance(entry, tuple) and len(entry) == 2 and isinstance(entry[0], str)
                and dataclasses.is_dataclass(entry[1])):
            out.append(entry)
            continue
        if not isinstance(entry, dict) or not isinstance(entry.get("kind"), str):
            raise ConfigError(f"{source}: {where}: expected a table with kind = NAME and "
                              f"the kind's parameters, got {entry!r}")
        try:
            cls = wrapper_class(entry["kind"], key=f"{where}.kind")
        except ConfigError as exc:
            raise ConfigError(f"{source}: {exc}") from None
        params = {k: v for k, v in entry.items() if k != "kind"}
        out.append((entry["kind"], _build(cls.Params, params, f"{where}.", source)))
    return tuple(out)


def _coerce_ports(value: Any, n: int, where: str) -> str | tuple[str, ...]:
    """One port (a non-empty string) or a list of ``n`` of them."""
    if isinstance(value, str) and value.strip():
        return value
    if (isinstance(value, (list, tuple)) and len(value) == n
            and all(isinstance(v, str) and v.strip() for v in value)):
        return tuple(value)
    raise ConfigError(f"{where}: expected a port (\"/dev/ttyUSB0\", \"socket://host:port\") or a "
                      f"list of {n} ports, one per unit; got {value!r}")


def _build(cls: type, data: dict, prefix: str, source: str) -> Any:
    names = {f.name: f for f in dataclasses.fields(cls)}
    for key in data:
        if key not in names:
            allowed = ", ".join(names) or "none (this table has no keys)"
            raise ConfigError(f"{source}: unknown key '{prefix}{key}'; allowed: {allowed}")
    defaults = cls()
    kwargs = {}
    for name, f in names.items():
        where = f"{source}: {prefix}{name}"
        if f.metadata.get("settings_of"):
            kwargs[name] = _build_settings(cls, data, f, prefix, source)
            continue
        sub = getattr(defaults, name)
        if name not in data and not _has_settings(sub):
            continue
        value = data.get(name, {})
        if dataclasses.is_dataclass(sub):
            if not isinstance(value, dict):
                raise ConfigError(f"{where}: expected a table [{prefix}{name}]")
            if hasattr(type(sub), "upgrade"):  # keys of older versions
                value = type(sub).upgrade(value, where)
            # section defaults (e.g. camera positions) stay unless overridden
            merged = {**_as_dict(sub), **value}
            kwargs[name] = _build(type(sub), merged, f"{prefix}{name}.", source)
        elif f.metadata.get("wrappers"):
            kwargs[name] = _coerce_wrappers(value, source, f"{prefix}{name}")
        else:
            kwargs[name] = _coerce(value, f, where)
    return cls(**kwargs)


def _has_settings(obj: Any) -> bool:
    """A section with a table of its named part's own dataclass (always built)."""
    return dataclasses.is_dataclass(obj) and any(f.metadata.get("settings_of")
                                                 for f in dataclasses.fields(obj))


def _build_settings(cls: type, data: dict, f: dataclasses.Field, prefix: str,
                    source: str) -> Any:
    """The table ``f`` of a section whose dataclass the section's named part declares
    (``[controller.settings]`` of ``controller.kind``); an unknown name is refused with
    the installed ones."""
    from softarm_cli.controllers import settings_class  # the registry reads entry points

    of = f.metadata["settings_of"]
    kind = data.get(of, getattr(cls(), of))
    if not isinstance(kind, str):
        raise ConfigError(f"{source}: {prefix}{of}: expected a name, got {kind!r}")
    try:
        settings = settings_class(kind, key=f"{prefix}{of}")
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    value = data.get(f.name)
    if value is None:
        value = {}
    if not isinstance(value, dict):
        raise ConfigError(f"{source}: {prefix}{f.name}: expected a table [{prefix}{f.name}]")
    return _build(settings, value, f"{prefix}{f.name}.", source)


def build_table(cls: type, data: dict, prefix: str, source: str) -> Any:
    """One frozen dataclass whose fields are made with ``_f`` (e.g. a sweep spec's
    ``[session]``) from TOML-shaped ``data``, checked as every config key is: unknown
    keys, types and ranges raise ConfigError with one line naming ``source`` and the key."""
    return _build(cls, data, prefix, source)


def _as_dict(obj: Any) -> dict:
    out = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        out[f.name] = _as_dict(v) if dataclasses.is_dataclass(v) else (list(v) if isinstance(v, tuple) else v)
    return out


def _parse_override(item: str) -> tuple[list[str], Any]:
    if "=" not in item:
        raise ConfigError(f"--set {item!r}: expected section.key=value, e.g. run.steps=200")
    key, raw = item.split("=", 1)
    path = key.strip().split(".")
    if len(path) < 2 or not all(path):
        raise ConfigError(f"--set {item!r}: expected section.key=value, e.g. run.steps=200")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()  # a bare word is a string: --set targets.start=random
    return path, value


# Keys of configs written before the controller kinds had their own settings (and
# grasp.gamma its own name): old key -> {the kind it served: where it lives now}
# ("" kind: whatever the kind). A key of another kind than the config's had no effect
# and is dropped.
_SETTINGS = "controller.settings."
_MOVED_CONTROLLER_KEYS: dict[str, dict[str, str]] = {
    "plus_init_targets": {"neural-map+": "network.init_targets"},
    "plus_jacobian_rate": {"neural-map+": "network.epsilon"},  # 0 meant network.epsilon
    "plus_rate_floor": {"neural-map+": _SETTINGS + "rate_floor"},
    "plus_anneal_steps": {"neural-map+": _SETTINGS + "anneal_steps"},
    "plus_anneal_from": {"neural-map+": _SETTINGS + "anneal_from"},
    "plus_sigma_end": {"neural-map+": _SETTINGS + "sigma_end"},
    "plus_secant": {"neural-map+": _SETTINGS + "secant"},
    "plus_approach_psi": {"neural-map+": "approach.below_psi"},
    "plus_approach_s": {"neural-map+": "approach.hold_s"},
    "max_step_psi": {"broyden": _SETTINGS + "max_step_psi", "table": _SETTINGS + "max_step_psi"},
    "broyden_rate": {"broyden": _SETTINGS + "rate"},
    "table_memory": {"table": _SETTINGS + "memory"},
    "table_neighbours": {"table": _SETTINGS + "neighbours"},
    "table_ridge": {"table": _SETTINGS + "ridge"},
}
_RENAMED_KEYS = {"grasp.gamma": "grasp.rate_time_scale"}
# Settings that left a kind's [controller.settings] for a section of every kind:
# (kind, setting) -> where it lives now. Of another kind they did not exist.
_MOVED_SETTINGS = {("neural-map+", "approach_psi"): "approach.below_psi",
                   ("neural-map+", "approach_s"): "approach.hold_s"}


def migrate(data: dict) -> list[str]:
    """Read the keys of an older config (a recording's, a user's file, a sweep spec's
    overrides) into today's form, in place: neural-map+'s, broyden's and table's
    ``controller.*`` keys into ``[controller.settings]`` (babbling into
    ``network.init_targets``, eq. 11's epsilon into ``network.epsilon``), those of a
    kind the config does not use dropped, neural-map+'s approach from below into
    ``[approach]`` (every kind's now), ``grasp.gamma`` to ``grasp.rate_time_scale``.
    Returns one line per old key (what it became), for a deprecation note. Pure."""
    notes: list[str] = []
    for old, new in _RENAMED_KEYS.items():
        sec, key = old.split(".")
        table = data.get(sec)
        if isinstance(table, dict) and key in table:
            value = table.pop(key)
            if new.split(".")[1] not in table:
                table[new.split(".")[1]] = value
            notes.append(f"{old} is now {new}")
    c = data.get("controller")
    if not isinstance(c, dict):
        return notes
    kind = c.get("kind", "neural-map")
    settings = c.get("settings")
    for (owner, old), new in _MOVED_SETTINGS.items():
        if kind != owner or not isinstance(settings, dict) or old not in settings:
            continue
        value = settings.pop(old)
        if _get_key(data, new.split(".")) is not None:
            notes.append(f"controller.settings.{old} is dropped ({new} is given)")
            continue
        set_key(data, new.split("."), value, f"controller.settings.{old}")
        notes.append(f"controller.settings.{old} is now {new}")
    for old in [k for k in c if k in _MOVED_CONTROLLER_KEYS]:
        value = c.pop(old)
        new = _MOVED_CONTROLLER_KEYS[old].get(kind)
        if new is None:
            notes.append(f"controller.{old} is dropped (it was "
                         f"{'/'.join(_MOVED_CONTROLLER_KEYS[old])}'s; controller.kind is "
                         f"{kind!r})")
            continue
        if old == "plus_jacobian_rate" and value == 0:
            notes.append(f"controller.{old} = 0 is dropped (network.epsilon applies)")
            continue
        # a setting given in the new form wins; [network]'s keys do not: a config of
        # before always has them, and neural-map+ read its own key instead
        if (new.startswith(_SETTINGS) or new.startswith("approach.")) \
                and _get_key(data, new.split(".")) is not None:
            notes.append(f"controller.{old} is dropped ({new} is given)")
            continue
        set_key(data, new.split("."), value, f"controller.{old}")
        notes.append(f"controller.{old} is now {new}")
    return notes


def _get_key(data: dict, keys: typing.Sequence[str]) -> Any:
    node: Any = data
    for k in keys:
        if not isinstance(node, dict) or k not in node:
            return None
        node = node[k]
    return node


def config_from_dict(data: dict, source: str = "<config>", warn=None) -> Config:
    """Build and validate a Config from TOML-shaped data (older keys read by
    :func:`migrate`; ``warn`` gets a one-line deprecation note for each); raises
    ConfigError."""
    notes = migrate(data)
    if warn is not None:
        for note in notes:
            warn(f"{source}: {note} (the old name is read, but will go)")
    cfg = _build(Config, data, "", source)
    validate_whole(cfg, source)
    return cfg


def load_config(path: str | Path | None = None, overrides: typing.Sequence[str] = (),
                warn=None) -> Config:
    """Load ``path`` (or the defaults when None), apply ``--set`` overrides, validate;
    ``warn`` gets the deprecation notes of older keys.

    Raises ConfigError with one line naming the file and key.
    """
    source = str(path) if path is not None else "<defaults>"
    data = read_toml(path, "config file") if path is not None else {}
    _apply_overrides(data, overrides)
    return config_from_dict(data, source + (" with --set" if overrides else ""), warn)


def read_toml(path: str | Path, what: str) -> dict:
    """The TOML-shaped data of a file (blocks on reading). ConfigError with one line
    naming the file when it cannot be read or is not TOML."""
    try:
        text = Path(path).read_text()
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise ConfigError(f"{path}: cannot read {what} ({reason})") from None
    if text.startswith("\ufeff"):  # tomllib's own line would be "Invalid statement (at line 1)"
        raise ConfigError(f"{path}: starts with a byte-order mark (BOM, some Windows editors "
                          "add it); TOML is plain UTF-8: save the file without the BOM")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None


def set_key(data: dict, keys: typing.Sequence[str], value: Any, where: str) -> None:
    """Put one ``section.key`` value into TOML-shaped ``data`` (in place); ``where``
    names the override in the error when a part of the path is not a section."""
    node = data
    for k in keys[:-1]:
        node = node.setdefault(k, {})
        if not isinstance(node, dict):
            raise ConfigError(f"{where}: '{k}' is not a section")
    key = keys[-1]
    if list(keys[:-1]) == ["record"]:  # an old key given last replaces the new one
        key, value = RecordConfig.rename(key, value, where)
        for old, (new, _) in RecordConfig.RENAMED.items():
            if new == key:
                node.pop(old, None)
    node[key] = value


def _apply_overrides(data: dict, overrides: typing.Sequence[str]) -> None:
    """Put ``--set section.key=value`` items into TOML-shaped ``data`` (in place)."""
    for item in overrides:
        keys, value = _parse_override(item)
        set_key(data, keys, value, f"--set {item!r}")


def config_from_toml(text: str, source: str = "<recorded config>",
                     overrides: typing.Sequence[str] = (),
                     fresh_sections: typing.Sequence[str] = ()) -> Config:
    """Load a configuration from TOML text (as recorded in an MCAP's metadata), with
    ``--set``-style overrides (e.g. another arm for `softarm evaluate --arm serial`).
    ``fresh_sections``: tables of the text that are ignored and take the defaults (plus
    overrides) instead: the grasp demo's ``workcell`` is the demo's, not the training's."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML ({exc})") from None
    for name in fresh_sections:
        data.pop(name, None)
    _recorded_before(data)
    _apply_overrides(data, overrides)
    return config_from_dict(data, source + (" with --set" if overrides else ""))


# settings whose default changed after recordings were made with an older one: what a
# recorded config that does not name the key (a dump of before it existed) learnt with.
# table's fine-move Jacobian: the ridge's random prior and no secant until issue 21.
_DEFAULTS_OF_BEFORE = {"table": {"prior": "random", "secant": 0.0}}


def _recorded_before(data: dict) -> None:
    """In place: a recorded config (always a complete dump) that lacks one of its kind's
    settings in ``_DEFAULTS_OF_BEFORE`` was recorded before that key existed; it gets the
    value it ran with, not today's default. Pure."""
    c = data.get("controller")
    if not isinstance(c, dict):
        return
    before = _DEFAULTS_OF_BEFORE.get(c.get("kind", "neural-map"))
    if before is None:
        return
    settings = c.setdefault("settings", {})
    if isinstance(settings, dict):
        for key, value in before.items():
            settings.setdefault(key, value)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, tuple) and len(v) == 2 and isinstance(v[0], str) \
            and dataclasses.is_dataclass(v[1]):  # an arm wrapper: (kind, its Params)
        items = [("kind", v[0])] + [(f.name, getattr(v[1], f.name))
                                    for f in dataclasses.fields(v[1])]
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in items) + "}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(type(v))


def dump_toml(cfg: Config) -> str:
    """The complete configuration as TOML, with each key's help as a comment (a table
    inside a section, ``[controller.settings]``, after the section's own keys)."""
    lines = ["# softarm configuration (complete; `softarm config show` prints it)"]

    def table(name: str, obj: Any) -> None:
        lines.append("")
        lines.append(f"[{name}]")
        inner = []
        for f in dataclasses.fields(obj):
            v = getattr(obj, f.name)
            if dataclasses.is_dataclass(v):
                inner.append((f"{name}.{f.name}", v))
                continue
            if f.metadata.get("wrappers") and not v:
                # no arm wrappers: written only when there are some, so a config without
                # them is the same text as before the key existed (a sweep compares its
                # trials' recorded configs as text when it resumes)
                continue
            help_ = f.metadata.get("help", "")
            lines.append(f"{f.name} = {_toml_value(v)}" + (f"  # {help_}" if help_ else ""))
        for sub, v in inner:
            table(sub, v)

    for sec in dataclasses.fields(cfg):
        table(sec.name, getattr(cfg, sec.name))
    return "\n".join(lines) + "\n"

