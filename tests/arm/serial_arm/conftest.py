"""Fixtures for the serial arm: the emulator on real pseudo-terminals, and configs that
point a SerialArm at it."""

from __future__ import annotations

import pytest

from softarm_cli.arm.factory import make_emulator as build_emulator
from softarm_cli.arm.serial.emulator import Emulator
from softarm_cli.config import load_config


def serial_sets(emu: Emulator) -> list[str]:
    """--set overrides that connect a SerialArm to ``emu``."""
    ports = emu.ports
    port = f'"{ports[0]}"' if len(ports) == 1 else "[" + ",".join(f'"{p}"' for p in ports) + "]"
    return ["arm.backend=serial", f"arm.port={port}",
            f'camera1.source="{emu.camera_urls[0]}"', f'camera2.source="{emu.camera_urls[1]}"']


def _emulators():
    started = []

    def make(*sets: str, seed: int = 0, place=None) -> Emulator:
        emu = build_emulator(load_config(None, list(sets)), seed=seed, place=place).start()
        started.append(emu)
        return emu

    yield make
    for emu in started:
        emu.stop()


@pytest.fixture
def make_emulator():
    """make_emulator(*sets, seed=0, place=None) -> a started Emulator (stopped after the
    test). ``place(cfg, rng) -> pressures``: the workcell's placement rule, with
    ``"emulator.workcell=true"``."""
    yield from _emulators()


@pytest.fixture(scope="module")
def make_module_emulator():
    """As ``make_emulator``, but stopped after the test module (one emulator shared by
    a module's tests)."""
    yield from _emulators()


def host_config(emu: Emulator, *sets: str):
    return load_config(None, serial_sets(emu) + list(sets))
