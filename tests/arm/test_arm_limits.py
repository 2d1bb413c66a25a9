"""The one pressure-limit rule: both tubes of a joint within 0 .. arm.pressure_max_psi."""

import dataclasses

import numpy as np
import pytest

from softarm_cli.arm.limits import clamp_pressures, pressure_limits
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
