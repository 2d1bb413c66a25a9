"""The one pressure-limit rule: both tubes of a joint within 0 .. arm.pressure_max_psi."""

import dataclasses

import numpy as np
import pytest

from softarm_cli.arm.limits import clamp_pressures, pressure_counts, pressure_limits
from softarm_cli.config import Config, load_config
from softarm_cli.errors import ConfigError


def _arm(total, pmax=60.0):
    return dataclasses.replace(Config().arm, total_pressure_psi=list(total), pressure_max_psi=pmax)


def test_limits_keep_both_tubes_in_range():
    lo, hi = pressure_limits(_arm([60, 80, 40, 120, 0], pmax=60.0))
    np.testing.assert_allclose(lo, [0, 20, 0, 60, 0])
    np.testing.assert_allclose(hi, [60, 60, 40, 60, 0])


def test_clamp_clips_each_joint_into_its_range():
    arm = _arm([60, 80, 40, 60, 60])
    got = clamp_pressures(arm, [-5, 10, 50, 30, 61])
    np.testing.assert_allclose(got, [0, 20, 40, 30, 60])
    total = np.asarray(arm.total_pressure_psi)
    assert np.all(got <= arm.pressure_max_psi) and np.all(total - got <= arm.pressure_max_psi)


def test_counts_are_the_nearest_step_inside_the_allowed_range():
    # 3 bits over 0 .. 70 psi: steps of 10 psi; total 75 makes joint 1's range 5 .. 70
    arm = dataclasses.replace(_arm([75, 60, 60, 70, 30], pmax=70.0), pressure_bits=3)
    got = pressure_counts(arm, [5.0, 34.9, 35.1, 70.0, 30.0])
    # 5 psi rounds to 0 or 10: 0 is below the range, so 10 (inwards); 30 is joint 5's top
    np.testing.assert_array_equal(got, [1, 3, 4, 7, 3])
    assert got.dtype.kind == "i"
    lo, hi = pressure_limits(arm)
    sent = got * 10.0
    assert np.all(sent >= lo - 1e-9) and np.all(sent <= hi + 1e-9)
    # every value in range lands within half a step, or one step when a limit is off-grid
    rng = np.random.default_rng(0)
    for _ in range(200):
        p = rng.uniform(lo, hi)
        err = np.abs(pressure_counts(arm, p) * 10.0 - p)
        assert np.all(err <= np.where((p - lo < 5) & (lo % 10 != 0), 10.0, 5.0) + 1e-9)


def test_config_refuses_a_total_no_pressure_satisfies():
    with pytest.raises(ConfigError, match="total_pressure_psi"):
        load_config(None, ["arm.total_pressure_psi=[130,60,60,60,60]"])


def test_config_refuses_home_outside_the_allowed_range():
    # total 80 with max 60: tube 1 must be at least 20 psi, home 10 would put 70 on tube 2
    with pytest.raises(ConfigError, match="home_pressure_psi"):
        load_config(None, ["arm.total_pressure_psi=[80,60,60,60,60]",
                           "arm.home_pressure_psi=[10,30,30,30,30]"])


def test_config_refuses_targets_outside_the_allowed_range():
    with pytest.raises(ConfigError, match="targets.pressure"):
        load_config(None, ["arm.total_pressure_psi=[30,60,60,60,60]",
                           "arm.home_pressure_psi=[20,30,30,30,30]"])
