"""The controller kinds by name: the built-ins and those installed packages add through
the ``softarm.controllers`` entry-point group (softarm_cli/registry.py).

A name stands for a :class:`~softarm_cli.control.controller.ControllerKind` (the
controller class itself for the built-ins): its ``Settings`` dataclass is the table
``[controller.settings]``, ``initial`` and ``from_arrays`` build one, ``babble_targets``
says how many targets to observe before learning. A fresh controller is made one way:
:func:`new_controller` -> the kind's ``initial`` (for the two maps, which then call
``control.neural.build_map``, the one factory of a position map). This is the only
place that goes from ``controller.kind`` to code; the control/ layer stays pure (this
module reads entry points, so it lives above it). Nothing here blocks, but the first
lookup imports the plug-ins' modules.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from softarm_cli.control.broyden import BroydenController
from softarm_cli.control.controller import Controller, ControllerKind
from softarm_cli.control.mlp import MLPController
from softarm_cli.control.neural import MapController, PlusMapController
from softarm_cli.control.table import TableController
from softarm_cli.registry import Registry

CONTROLLERS: Registry[ControllerKind] = Registry("controller", "softarm.controllers")
for _kind in (MapController, PlusMapController, BroydenController, TableController,
              MLPController):
    CONTROLLERS.register(_kind.kind)(_kind)
BUILTIN = ("neural-map", "neural-map+", "broyden", "table", "mlp")


def kind_of(cfg) -> ControllerKind:
    """The kind ``cfg.controller.kind`` names (a ConfigError lists the installed ones)."""
    return CONTROLLERS.get(cfg.controller.kind, key="controller.kind")


def settings_class(kind: str, key: str = "controller.kind") -> type:
    """The dataclass of ``[controller.settings]`` for ``kind``."""
    return getattr(CONTROLLERS.get(kind, key=key), "Settings", _NoSettings)


@dataclass(frozen=True)
class _NoSettings:
    """The settings of a kind that declares none: an empty table."""


def new_controller(cfg, rng: np.random.Generator,
                   seen_px: np.ndarray | None = None) -> Controller:
    """A fresh controller of ``cfg.controller.kind`` drawn from ``rng``; ``seen_px``
    ((K, 4) px): babbled target positions, for the kinds that start from them."""
    return kind_of(cfg).initial(cfg, rng, seen_px)


def controller_from_arrays(cfg, arrays: dict) -> Controller:
    """The controller of ``cfg.controller.kind`` saved as ``arrays`` (a snapshot's);
    ControllerError when they do not fit."""
    return kind_of(cfg).from_arrays(cfg, arrays)


def babble_targets(cfg, kind=None) -> int:
    """How many target positions ``kind`` (default: the kind ``cfg`` names) observes
    before learning starts (0: none)."""
    kind = kind_of(cfg) if kind is None else kind
    return int(kind.babble_targets(cfg)) if hasattr(kind, "babble_targets") else 0


def grasp_refusal(cfg) -> str:
    """Why `softarm grasp train` cannot learn with ``cfg``'s kind ("" when it can)."""
    kind = kind_of(cfg)
    return getattr(kind, "grasp_refusal", "it declares no grasp support (grasp_refusal)")
