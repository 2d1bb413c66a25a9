"""How a config key is declared: a dataclass field with its help text, its allowed range
and (for lists) its length, which the loader (config/machinery.py) checks on load. Any
component's settings use it: the sections of config/schema.py, a controller kind's
``Settings`` beside its code, a sweep spec's [session]. Pure."""

from __future__ import annotations

from dataclasses import field
from typing import Any


def _f(default: Any, help: str, lo: float | None = None, hi: float | None = None,
       choices: tuple[str, ...] | None = None, length: int | None = None,
       ports: int | None = None, settings_of: str | None = None) -> Any:
    """A config field with its help text, its allowed range and (for lists) its length.

    ``ports=N``: a string, or a list of N strings (one serial line per unit).
    ``settings_of="kind"``: a table whose dataclass is the one the part named by the
    section's ``kind`` declares (``[controller.settings]``)."""
    meta = {"help": help, "min": lo, "max": hi, "choices": choices, "length": length,
            "ports": ports, "settings_of": settings_of}
    if isinstance(default, list):
        return field(default_factory=lambda d=tuple(default): tuple(d), metadata=meta)
    return field(default=default, metadata=meta)


field_spec = _f  # the public name: other frozen tables checked like the config


