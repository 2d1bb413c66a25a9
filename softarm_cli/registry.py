"""Registries of named parts that third parties can fill: controllers, experiments, arm
wrappers.

A built-in part registers itself by name with :meth:`Registry.register` (a decorator) in
the module that defines it; an installed package adds to a registry through a Python
entry point in the registry's group (``softarm.controllers``, ``softarm.experiments``,
``softarm.arm_wrappers``), for example in its pyproject.toml::

    [project.entry-points."softarm.controllers"]
    gauss-map = "softarm_gauss_map:GaussMapController"

An entry point names the object itself; its name is the part's name. Entry points are
read with :mod:`importlib.metadata` on the first lookup, once per process, so importing
softarm loads no plug-in. An unknown name is refused with one line that lists the names
installed.

Pure bookkeeping: the standard library only, nothing blocks (but loading an entry point
imports its module).
"""

from __future__ import annotations

from importlib import import_module
from importlib.metadata import entry_points
from typing import Callable, Generic, Iterator, TypeVar

from softarm_cli.errors import ConfigError

T = TypeVar("T")


class Registry(Generic[T]):
    """Parts of one sort found by name: the built-ins (``builtins``: modules imported on
    the first lookup, each registering its parts) and the entry points of ``group``."""

    def __init__(self, sort: str, group: str, builtins: tuple[str, ...] = ()) -> None:
        self.sort = sort  # "controller", "experiment", ... (for messages)
        self.group = group
        self._builtins = builtins
        self._parts: dict[str, T] = {}
        self._origin: dict[str, str] = {}  # name -> "built-in" or the distribution
        self._loaded = False

    def register(self, name: str) -> Callable[[T], T]:
        """Decorator: register the decorated object under ``name``; a name taken twice
        is a programming error (ValueError), not silently replaced."""

        def add(part: T) -> T:
            self._add(name, part, "built-in")
            return part

        return add

    def _add(self, name: str, part: T, origin: str) -> None:
        if name in self._parts and self._parts[name] is not part:
            raise ValueError(f"{self.sort} {name!r} is registered twice "
                             f"({self._origin[name]} and {origin})")
        self._parts[name] = part
        self._origin[name] = origin

    def _load(self) -> None:
        if self._loaded:
            return
        self._loaded = True  # before the imports: a built-in module may look itself up
        for module in self._builtins:
            import_module(module)
        for ep in entry_points(group=self.group):
            if ep.name in self._parts and self._origin[ep.name] == "built-in":
                raise ConfigError(f"the installed package {_dist(ep)} adds a {self.sort} "
                                  f"{ep.name!r}, a name softarm has built in; rename its "
                                  f"entry point in group {self.group}")
            try:
                part = ep.load()
            except Exception as exc:  # a broken plug-in must not hide the others' names
                raise ConfigError(f"the {self.sort} {ep.name!r} of the installed package "
                                  f"{_dist(ep)} does not load ({ep.value}): "
                                  f"{type(exc).__name__}: {exc}") from exc
            self._add(ep.name, part, _dist(ep))

    def names(self) -> list[str]:
        """Every registered name, built-ins and plug-ins, sorted."""
        self._load()
        return sorted(self._parts)

    def origin(self, name: str) -> str:
        """``"built-in"`` or the name of the distribution whose entry point added it."""
        self.get(name)
        return self._origin[name]

    def get(self, name: str, key: str | None = None) -> T:
        """The part called ``name``; an unknown name is a ConfigError naming ``key`` (the
        config key it came from, when there is one) and listing the installed names."""
        self._load()
        try:
            return self._parts[name]
        except KeyError:
            where = f"{key} = {name!r}" if key else f"{self.sort} {name!r}"
            raise ConfigError(f"{where}: no such {self.sort}; installed: "
                              f"{', '.join(self.names())}") from None

    def __contains__(self, name: str) -> bool:
        self._load()
        return name in self._parts

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())


def _dist(ep) -> str:
    dist = getattr(ep, "dist", None)
    return getattr(dist, "name", None) or ep.value.split(":")[0]
