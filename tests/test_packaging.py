"""The package as an installer and a host process see it: every third-party module it
imports is a declared dependency, importing it leaves the environment alone, the
simulator chooses MuJoCo's rendering backend, and the pytest config turns the
package's own DeprecationWarnings into errors."""

from __future__ import annotations

import ast
import importlib.metadata
import json
import os
import re
import subprocess
import sys
import tomllib
import warnings
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "softarm_cli"


def _normalise(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _imported_top_level_modules() -> dict[str, set[str]]:
    """Top-level module -> the package files that import it (absolute imports only)."""
    found: dict[str, set[str]] = {}
    for path in PACKAGE.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                found.setdefault(name.split(".")[0], set()).add(str(path.relative_to(REPO)))
    return found


def test_every_third_party_import_is_a_declared_dependency():
    declared = set()
    for req in tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]:
        declared.add(_normalise(re.split(r"[<>=!~;\[ ]", req, maxsplit=1)[0]))
    providers = importlib.metadata.packages_distributions()
    undeclared = {}
    for module, files in _imported_top_level_modules().items():
        if module in sys.stdlib_module_names or module in ("softarm_cli", "__future__"):
            continue
        dists = {_normalise(d) for d in providers.get(module, [])}
        assert dists, f"{module} (imported by {sorted(files)}) comes from no installed package"
        if not dists & declared:
            undeclared[module] = (sorted(dists), sorted(files))
    assert not undeclared, f"imported but not in [project] dependencies: {undeclared}"


def _run(code: str, **env: str | None) -> dict:
    """Run ``code`` in a fresh interpreter (MUJOCO_GL unset unless given); its last
    stdout line, as JSON."""
    child_env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    for key, value in env.items():
        if value is not None:
            child_env[key] = value
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=child_env, timeout=120, cwd=REPO)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_importing_the_package_leaves_the_environment_unchanged():
    """What the package's own modules change, the third-party modules they import
    imported first (OpenCV's loader sets LD_LIBRARY_PATH when cv2 is imported)."""
    third_party = sorted(m for m in _imported_top_level_modules()
                         if m not in sys.stdlib_module_names
                         and m not in ("softarm_cli", "__future__"))
    code = (f"import json, os\nimport {', '.join(third_party)}\nbefore = dict(os.environ)\n"
            "import softarm_cli, softarm_cli.cli, softarm_cli.runner, softarm_cli.viz.view\n"
            "print(json.dumps({'changed': sorted(k for k in set(before) | set(os.environ)\n"
            "                  if before.get(k) != os.environ.get(k))}))")
    assert _run(code) == {"changed": []}


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="egl is MuJoCo's Linux backend")
def test_the_simulator_chooses_egl_when_unset_and_keeps_a_choice():
    code = ("import json, os\nimport softarm_cli.arm.sim\n"
            "from mujoco.rendering.classic import gl_context\n"
            "print(json.dumps({'env': os.environ.get('MUJOCO_GL'),\n"
            "                  'mujoco': gl_context._MUJOCO_GL}))")
    assert _run(code) == {"env": "egl", "mujoco": "egl"}
    assert _run(code, MUJOCO_GL="osmesa") == {"env": "osmesa", "mujoco": "osmesa"}


def test_a_deprecation_warning_from_the_package_fails_the_test_run():
    """The filterwarnings of pyproject.toml, as this very test runs under it: a
    DeprecationWarning attributed to a softarm_cli module is raised, one from a
    third-party module (or a module merely named like the package) is not."""
    def warn_from(module: str) -> None:
        warnings.warn_explicit("old API", DeprecationWarning, f"{module}.py", 1, module=module,
                               registry={})

    for module in ("softarm_cli", "softarm_cli.viz.view", "softarm_cli.arm.sim.arm"):
        with pytest.raises(DeprecationWarning):
            warn_from(module)
    for module in ("rerun.archetypes.clear_ext", "softarm_cli_extra"):
        with warnings.catch_warnings(record=True) as caught:
            warn_from(module)
        assert [w.category for w in caught] == [DeprecationWarning], module
