"""The layering of docs/architecture.md, checked on the source with the standard
library's ``ast``: what each folder may import, where a backend is picked, and that no
module reaches for another's private names. Imports inside functions count too.
"""

from __future__ import annotations

import ast
import sys
from dataclasses import dataclass
from pathlib import Path


REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "softarm_cli"

# Modules a pure layer (no I/O, no clock, no simulator, recorder or viewer) may use.
PURE_STDLIB = {"__future__", "abc", "collections", "dataclasses", "enum", "functools",
               "heapq", "itertools", "math", "typing"}
# scikit-learn: the mlp kind's MLPRegressor (computation only; `softarm check controller
# mlp` watches its learning for I/O and clocks)
PURE_THIRD_PARTY = {"numpy", "sklearn"}
# The outside world: simulator, recorder, viewer, devices, images, plots.
OUTSIDE = ("mujoco", "mcap", "mcap_protobuf", "foxglove_schemas_protobuf", "google.protobuf",
           "rerun", "rerun_cli", "serial", "cv2", "matplotlib", "zstandard", "pyarrow", "av")
BACKENDS = ("softarm_cli.arm.sim", "softarm_cli.arm.serial")


@dataclass(frozen=True)
class Import:
    source: str  # the importing module, e.g. softarm_cli.viz.view
    where: str  # path:line, for the message
    module: str  # the module imported (a submodule when ``from pkg import submodule``)
    name: str | None  # the name taken from it, if any


def _module_of(path: Path) -> str:
    parts = path.relative_to(REPO).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_module(dotted: str) -> bool:
    base = REPO.joinpath(*dotted.split("."))
    return base.with_suffix(".py").exists() or (base / "__init__.py").exists()


def _imports_of(path: Path) -> list[Import]:
    src = _module_of(path)
    package = src if path.name == "__init__.py" else src.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        where = f"{path.relative_to(REPO)}:{getattr(node, 'lineno', 0)}"
        if isinstance(node, ast.Import):
            out += [Import(src, where, a.name, None) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[:len(package.split(".")) - (node.level - 1)]
                base = ".".join(up + ([base] if base else []))
            for a in node.names:
                sub = f"{base}.{a.name}"
                if base.startswith("softarm_cli") and _is_module(sub):
                    out.append(Import(src, where, sub, None))
                else:
                    out.append(Import(src, where, base, a.name))
    return out


ALL = [imp for p in sorted(PACKAGE.rglob("*.py")) for imp in _imports_of(p)]


def _under(module: str, prefixes) -> bool:
    if isinstance(prefixes, str):
        prefixes = (prefixes,)
    return any(module == p or module.startswith(p + ".") for p in prefixes)


def _broken(importers, allowed=None, forbidden=()) -> list[str]:
    """Imports by modules under ``importers`` outside ``allowed`` (a predicate) or under
    ``forbidden`` prefixes; one line each."""
    bad = []
    for imp in ALL:
        if not _under(imp.source, importers):
            continue
        if (allowed is not None and not allowed(imp.module)) or _under(imp.module, forbidden):
            bad.append(f"{imp.where}: {imp.source} imports {imp.module}"
                       + (f".{imp.name}" if imp.name else ""))
    return bad


def _pure(module: str) -> bool:
    top = module.split(".")[0]
    return (top in PURE_STDLIB or top in PURE_THIRD_PARTY
            or _under(module, ("softarm_cli.config", "softarm_cli.errors",
                               "softarm_cli.control", "softarm_cli.geometry",
                               "softarm_cli.arm.limits")))


def test_the_controller_is_pure():
    """control/ (and the pressure-limit rule, and the serial wire protocol when it
    comes): numpy and plain computation, no I/O, no clock, no simulator or recorder."""
    pure = ("softarm_cli.control", "softarm_cli.arm.limits", "softarm_cli.arm.serial.protocol")
    assert not _broken(pure, allowed=_pure)


def test_the_registries_of_named_parts_live_above_the_pure_layers():
    """Finding a kind by name reads entry points (importlib.metadata: files), so the
    registry instances live in small modules of their own (softarm_cli/controllers.py,
    softarm_cli/experiments.py), which the pure layers never import: the built-in
    kinds are registered there, not by their modules."""
    pure = ("softarm_cli.control", "softarm_cli.arm.limits", "softarm_cli.geometry")
    assert not _broken(pure, forbidden=("softarm_cli.registry", "softarm_cli.controllers",
                                        "softarm_cli.experiments", "importlib"))
    assert not _broken("softarm_cli.sessions", forbidden=("softarm_cli.experiments",
                                                          "softarm_cli.registry"))
    seen = {(i.source, i.module) for i in ALL}
    assert ("softarm_cli.controllers", "softarm_cli.registry") in seen
    assert ("softarm_cli.experiments", "softarm_cli.registry") in seen


def test_the_controller_raises_its_own_errors_not_the_recorders():
    assert not [i for i in ALL if _under(i.source, "softarm_cli.control")
                and i.name == "RecordingError"]
    assert not _broken("softarm_cli.control", forbidden=("softarm_cli.record",))


def test_camera_geometry_lives_in_one_pure_module():
    assert (PACKAGE / "geometry.py").exists()
    assert not _broken("softarm_cli.geometry", allowed=_pure)


def test_sessions_see_the_arm_only_through_its_protocol():
    """Sessions use the Arm protocol (and the pressure rule), never a backend, never the
    recorder's files, the viewer, the simulator or a device."""
    arm_ok = ("softarm_cli.arm.protocol", "softarm_cli.arm.limits")
    bad = _broken("softarm_cli.sessions",
                  allowed=lambda m: not _under(m, "softarm_cli.arm") or _under(m, arm_ok))
    bad += _broken("softarm_cli.sessions", forbidden=(
        "softarm_cli.record.writer", "softarm_cli.record.reader", "softarm_cli.record.codec",
        "softarm_cli.viz", "softarm_cli.runner", "mcap", "rerun", "mujoco", "serial"))
    assert not bad


def test_vision_does_not_know_the_recorder():
    assert not _broken("softarm_cli.vision", forbidden=("softarm_cli.record",))


def test_vision_knows_no_session_controller_or_viewer():
    assert not _broken("softarm_cli.vision", forbidden=(
        "softarm_cli.sessions", "softarm_cli.control", "softarm_cli.viz", *BACKENDS,
        "softarm_cli.arm.factory", "mujoco", "mcap", "rerun"))


def test_the_recorder_knows_no_viewer_and_no_arm():
    assert not _broken("softarm_cli.record", forbidden=(
        "softarm_cli.viz", "softarm_cli.arm", "softarm_cli.sessions", "softarm_cli.control",
        "softarm_cli.runner", "rerun", "rerun_cli", "mujoco", "serial"))


def test_the_viewer_draws_events_and_knows_no_arm_or_session():
    assert not _broken("softarm_cli.viz", forbidden=(
        "softarm_cli.arm", "softarm_cli.sessions", "softarm_cli.control",
        "softarm_cli.vision", "softarm_cli.runner", "mujoco", "serial"))


def test_the_arm_knows_nothing_above_it():
    assert not _broken("softarm_cli.arm", forbidden=(
        "softarm_cli.sessions", "softarm_cli.control", "softarm_cli.record",
        "softarm_cli.viz", "softarm_cli.vision", "softarm_cli.runner", "mcap", "rerun"))


def test_a_backend_is_picked_in_one_place():
    """Outside arm/, only arm/factory.py names a backend; a backend imports no other."""
    outside = [i for i in ALL if _under(i.module, BACKENDS)
               and not _under(i.source, "softarm_cli.arm")]
    assert not [f"{i.where}: {i.source} imports {i.module}" for i in outside]
    assert not _broken("softarm_cli.arm.sim", forbidden=("softarm_cli.arm.serial",))
    assert not _broken("softarm_cli.arm.serial", forbidden=("softarm_cli.arm.sim",))
    assert not [i.where for i in ALL if _under(i.module, BACKENDS)
                and _under(i.source, ("softarm_cli.arm.protocol", "softarm_cli.arm.limits"))]


def test_arm_wrappers_know_the_protocol_not_a_backend_or_the_config():
    """arm/wrappers.py wraps any Arm through its protocol; the config imports it to check
    the wrappers' parameters, so it must not import the config back (no circle)."""
    assert not _broken("softarm_cli.arm.wrappers", forbidden=(
        *BACKENDS, "softarm_cli.config", "softarm_cli.arm.factory", "mujoco", "serial"))
    assert ("softarm_cli.arm.factory", "softarm_cli.arm.wrappers", "apply_wrappers") in {
        (i.source, i.module, i.name) for i in ALL}


def test_nothing_imports_the_cli():
    assert not [f"{i.where}: {i.source}" for i in ALL
                if i.module == "softarm_cli.cli" or (i.module == "softarm_cli" and i.name == "cli")]


def test_no_module_uses_another_modules_private_names():
    """``from softarm_cli.x import _name`` or ``x._name`` on an imported package module."""
    bad = [f"{i.where}: {i.source} imports {i.module}.{i.name}" for i in ALL
           if i.module.startswith("softarm_cli") and i.name and i.name.startswith("_")
           and not i.name.startswith("__")]
    for path in sorted(PACKAGE.rglob("*.py")):
        tree = ast.parse(path.read_text(), str(path))
        aliases = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                aliases |= {(a.asname or a.name).split(".")[0] for a in node.names
                            if a.name.startswith("softarm_cli")}
            elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("softarm_cli"):
                aliases |= {a.asname or a.name for a in node.names
                            if _is_module(f"{node.module}.{a.name}")}
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) \
                    and node.value.id in aliases and node.attr.startswith("_") \
                    and not node.attr.startswith("__"):
                bad.append(f"{path.relative_to(REPO)}:{node.lineno}: {node.value.id}.{node.attr}")
    assert not bad


def test_the_rules_see_the_imports():
    """The checks above read what they claim to: a few imports known to be there."""
    seen = {(i.source, i.module, i.name) for i in ALL}
    assert ("softarm_cli.viz.view", "softarm_cli.record.events", "Observation") in seen
    assert ("softarm_cli.arm.sim.arm", "mujoco", None) in seen
    assert ("softarm_cli.viz.view", "softarm_cli.viz.paths", None) in seen  # from viz import paths
    assert any(i.source == "softarm_cli.arm.factory" and _under(i.module, BACKENDS) for i in ALL)
    assert _broken("softarm_cli.arm.sim", allowed=_pure)  # the simulator is not pure
    assert all(m in sys.stdlib_module_names for m in PURE_STDLIB - {"__future__"})
