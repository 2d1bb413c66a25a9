"""`softarm bench vision` through the CLI, on the real simulator: its counts add up and
its errors are those of lights found near the simulator's own projection (no speed is
asserted; the machine is shared)."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from softarm_cli.cli import app

runner = CliRunner()


def _bench(*args: str) -> dict:
    res = runner.invoke(app, ["bench", "vision", "--n", "3", *args])
    assert res.exit_code == 0, res.output
    # progress on stderr, the numbers alone on stdout
    assert "timing detection" in res.stderr and "timing detection" not in res.stdout
    return json.loads(res.stdout)


def test_bench_vision_accuracy_and_jitter_of_the_noisy_cameras():
    out = _bench("--postures", "3", "--wrist-psi", "0", "--jitter", "2", "--frames", "3")
    assert out["ccd_enabled"] is True
    t = out["timing"]
    assert t["calls"] == 3 and t["home_statuses"] == ["ok", "ok"]
    assert t["detect_lights_us_per_frame"] > 0
    assert t["locate_us_per_pair"] == pytest.approx(2 * t["locate_us_per_frame"], abs=0.2)

    a = out["accuracy"]
    assert a["postures"] == 3 and 0 <= a["ok_in_both_cameras"] <= 3
    ok = 0
    for cam in ("camera1", "camera2"):
        assert sum(a["statuses"][cam].values()) == 3  # one detection per posture and camera
        ok += a["statuses"][cam].get("ok", 0)
    assert a["lights"] == 2 * ok > 0  # two lights per camera that found them
    e = a["centroid_error_px"]
    # sub-pixel centroids (docs/plant.md: median ~0.1 px, max ~0.3 px over 30 postures)
    assert 0 < e["median"] <= e["p90"] <= e["max"] < 1.0
    if a["ok_in_both_cameras"]:
        assert 0 <= a["u_error_px"]["median"] <= a["u_error_px"]["max"] < 0.5

    j = out["jitter"]
    assert j["postures"] == 2 and j["postures_used"] <= 2 and j["frames"] == 3
    # the CCD noise moves a still arm's u, and by far less than a pixel
    assert 0 < j["sd_px_median"] <= j["sd_px_p90"] < 0.05
    assert 0 < j["largest_span_px"] < 0.2


def test_bench_vision_measures_the_configured_cameras():
    """--set ccd.enabled=false reaches the arm: the ideal render of a still arm does not
    move from frame to frame, and a part given 0 postures is left out."""
    out = _bench("--postures", "0", "--jitter", "1", "--frames", "3", "--set",
                 "ccd.enabled=false")
    assert out["ccd_enabled"] is False and out["accuracy"] is None
    assert out["jitter"]["postures_used"] == 1
    assert out["jitter"]["sd_px_median"] == 0.0 and out["jitter"]["largest_span_px"] == 0.0
