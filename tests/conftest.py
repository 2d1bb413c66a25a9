"""Shared test fixtures: configs for fast runs and the installed `softarm` command."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def softarm_exe() -> str:
    """The `softarm` console script installed beside this Python."""
    exe = Path(sys.executable).parent / "softarm"
    if exe.exists():
        return str(exe)
    found = shutil.which("softarm")
    assert found, "the softarm console script is not installed"
    return found
