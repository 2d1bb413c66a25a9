"""`softarm check controller`: every built-in kind keeps the contract, and each check
fails for a controller that breaks its rule (so a pass means something)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from softarm_cli import check
from softarm_cli.config import load_config
from softarm_cli.control.broyden import BroydenController
from softarm_cli.controllers import CONTROLLERS

BUILT_IN = ("broyden", "neural-map", "neural-map+", "table")
# the command's short run: fine moves from the first step at a fixed tolerance, no frames
SHORT = ["tolerance.amplitude_px=0", "tolerance.floor_px=3.0", "fine.max_moves=10",
         "record.frames=none"]


def _cfg(kind: str):
    return load_config(None, SHORT + [f'controller.kind="{kind}"'])


def test_the_built_in_kinds_are_the_registered_ones():
    assert set(BUILT_IN) <= set(CONTROLLERS.names())


@pytest.mark.parametrize("name", BUILT_IN)
def test_built_in_kinds_pass_the_pure_checks(name):
    kind = CONTROLLERS.get(name)
    cfg = _cfg(name)
    for line in (check.check_determinism(kind, cfg), check.check_snapshot(kind, cfg),
                 check.check_no_io(kind, cfg)):
        assert line.ok, (line.name, line.detail)


class _Unseeded(BroydenController):
    """Draws its start from the operating system's entropy, not the session's rng."""

    kind = "unseeded"

    @classmethod
    def initial(cls, cfg, rng, seen_px=None):
        return super().initial(cfg, np.random.default_rng(), seen_px)


class _Clocked(BroydenController):
    """Reads the clock on every coarse move."""

    kind = "clocked"

    def coarse(self, u):
        time.monotonic()
        return super().coarse(u)


class _Forgetful(BroydenController):
    """Its snapshot leaves out the Jacobian it learnt."""

    kind = "forgetful"

    def to_arrays(self):
        arrays = super().to_arrays()
        return {k: (np.zeros_like(v) if k == "M" else v) for k, v in arrays.items()}


def test_each_pure_check_fails_for_a_controller_that_breaks_it():
    cfg = _cfg("broyden")
    # broyden's random start is the one without exploratory probes
    unexplored = load_config(None, SHORT + ['controller.kind="broyden"',
                                            "controller.settings.explore=false"])
    assert not check.check_determinism(_Unseeded, unexplored).ok
    assert check.check_determinism(_Clocked, cfg).ok  # a clock alone is not randomness
    line = check.check_no_io(_Clocked, cfg)
    assert not line.ok and "monotonic" in line.detail, line.detail
    assert not check.check_snapshot(_Forgetful, cfg).ok


# The real run (target pressures, learns) of the built-in kinds is
# tests/sessions/test_controllers.py::test_every_kind_cuts_the_fine_moves_by_learning:
# check.short_run at 60-80 steps, with a margin (neural-map's learning:
# tests/sessions/test_learning.py; mlp's: tests/control/test_mlp.py); the whole command
# for one kind on the simulated arm is tests/control/test_broyden.py's region variant and
# tests/control/test_table_history.py's coarse config, and through the CLI for an
# installed plug-in tests/plugins/test_plugins.py.


class _Babbler(BroydenController):
    """Babbles three targets before learning and remembers what it was built from."""

    kind = "babbler"
    babbled: dict = {}
    restored: list = []

    @classmethod
    def babble_targets(cls, cfg):
        return 3

    @classmethod
    def initial(cls, cfg, rng, seen_px=None):
        ctrl = super().initial(cfg, rng, seen_px)
        if seen_px is not None:
            assert np.asarray(seen_px).shape == (3, 4)
            cls.babbled = {k: np.copy(v) for k, v in ctrl.to_arrays().items()}
        return ctrl

    @classmethod
    def from_arrays(cls, cfg, arrays):
        cls.restored.append({k: np.copy(v) for k, v in arrays.items()})
        return super().from_arrays(cfg, arrays)


@pytest.mark.slow
def test_the_unlearnt_run_starts_where_learning_started_babbling_included():
    # "the same fresh controller, learning off": for a kind that babbles, the controller
    # built from the babbled targets, not a second random start
    run = check.short_run(_Babbler, _cfg("broyden"), 4)
    assert len(run.learnt) == 2 and run.targets == 4
    assert _Babbler.babbled and len(_Babbler.restored) == 1
    start = _Babbler.restored[0]
    assert start.keys() == _Babbler.babbled.keys()
    for k, v in _Babbler.babbled.items():
        np.testing.assert_array_equal(start[k], v)
