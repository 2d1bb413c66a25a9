"""Lost lights are counted where they happen and add up in the report: a real run on the
simulator with camera 1 zoomed in (13 deg field of view) and a wide target box, so that
many targets leave its image, read back from its MCAP file; and the cause of a loss
from vision's result and the ground truth."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from softarm_cli.arm.protocol import GroundTruth
from softarm_cli.cli import app
from softarm_cli.record.events import Observation, StepSummary
from softarm_cli.record.reader import open_recording
from softarm_cli.sessions.observe import LOSS_CAUSES, loss_cause
from softarm_cli.vision.lights import FrameDetection, Sighting

# one xdist worker for this module, so that its module fixture (zoomed_run) is built once,
# not once on each worker that draws one of its tests
pytestmark = pytest.mark.xdist_group("lost-lights")

STEPS = 10
ZOOMED = ["camera1.fovy_deg=13", "targets.pressure_min_psi=[10.0, 30.0, 35.0]",
          "targets.pressure_max_psi=[50.0, 58.0, 58.0]", "tolerance.amplitude_px=0",
          "fine.max_moves=4"]


@pytest.fixture(scope="module")
def zoomed_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("lost") / "zoomed.mcap"
    args = ["train", "--steps", str(STEPS), "--out", str(out)]
    for s in ZOOMED:
        args += ["--set", s]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output + str(res.exception)
    rec = open_recording(out)
    return out, list(rec.events(kinds=(StepSummary,))), list(rec.events(kinds=(Observation,)))


def _failed(observations, *purposes) -> int:
    return sum(1 for o in observations if o.purpose in purposes and o.u is None)


def test_the_summaries_count_every_lost_observation(zoomed_run):
    _, summaries, observations = zoomed_run
    assert [s.step for s in summaries] == list(range(STEPS))
    thrown = sum(getattr(s, f"targets_lost_{c}") for s in summaries for c in LOSS_CAUSES)
    assert thrown == _failed(observations, "target") > 0
    assert sum(s.targets_lost_out_of_frame for s in summaries) > 0  # the zoomed camera
    assert sum(s.coarse_lost for s in summaries) == _failed(observations, "coarse")
    assert sum(s.fine_lost for s in summaries) == _failed(observations, "fine", "extra")


def test_report_rates_are_of_the_targets_drawn_and_the_moves_made(zoomed_run, tmp_path):
    out, summaries, observations = zoomed_run
    res = CliRunner().invoke(app, ["report", str(out), "--out", str(tmp_path), "--json"])
    assert res.exit_code == 0, res.output
    lost = json.loads(res.stdout)["lost_lights"]
    looked = {p: sum(o.purpose == p for o in observations) for p in ("target", "coarse")}
    # every target drawn and every move made was observed once, the lost ones included
    assert lost["targets_drawn"] == looked["target"]
    assert lost["coarse_moves"] == looked["coarse"]
    assert lost["fine_moves"] == sum(o.purpose in ("fine", "extra") for o in observations)
    assert lost["targets_lost"]["total"] == _failed(observations, "target")
    assert set(lost["targets_lost"]) == {*LOSS_CAUSES, "total"}
    assert lost["targets_lost_fraction"]["total"] == pytest.approx(
        _failed(observations, "target") / looked["target"])
    assert lost["coarse_lost_fraction"] == pytest.approx(
        _failed(observations, "coarse") / looked["coarse"])
    windows = json.loads(res.stdout)["windows"]
    assert sum(w["lost_targets"] for w in windows) == lost["targets_lost"]["total"]
    assert sum(w["lost_moves"] for w in windows) == lost["coarse_lost"] + lost["fine_lost"]


SIZES = ((565, 350), (565, 350))


def _det(camera: int, status: str, lights=((100.0, 100.0), (120.0, 100.0)), area=20.0):
    return FrameDetection(camera, status, tuple(lights), tuple(area for _ in lights))


def _sighting(d1: FrameDetection, d2: FrameDetection) -> Sighting:
    return Sighting((d1, d2), None, None, False, "test")


def _truth(px) -> GroundTruth:
    return GroundTruth(0.0, (0.0,) * 5, (20.0,) * 5, ((0, 0, 0), (0, 0, 0)), tuple(px),
                       (0.0, 0.0, 0.0))


INSIDE = ((100.0, 100.0), (120.0, 100.0), (300.0, 200.0), (320.0, 200.0))


def test_loss_cause_reads_vision_and_the_ground_truth():
    ok = _det(2, "ok")
    assert loss_cause(Sighting((_det(1, "ok"), ok), (1, 2, 3, 4), (1, 0, 0, 0), True, ""),
                      _truth(INSIDE), SIZES) is None
    # a light beyond the image's right edge, or with its disc over the bottom edge
    for px in ((600.0, 100.0), (100.0, 348.5)):
        truth = _truth((px, INSIDE[1], *INSIDE[2:]))
        assert loss_cause(_sighting(_det(1, "missing", lights=((120.0, 100.0),)), ok), truth,
                          SIZES) == "out_of_frame"
    # in the frame: vision's status says why
    assert loss_cause(_sighting(_det(1, "missing"), ok), _truth(INSIDE),
                      SIZES) == "hidden_or_faint"
    assert loss_cause(_sighting(_det(1, "merged", lights=((110.0, 100.0),)), ok),
                      _truth(INSIDE), SIZES) == "merged"
    assert loss_cause(_sighting(FrameDetection(1, "ok", INSIDE[:2], (20.0, 20.0)),
                                _det(2, "extra", lights=INSIDE[2:] + ((5.0, 5.0),))),
                      _truth(INSIDE), SIZES) == "extra"
    # camera 2's light is off its frame: camera 2 decides, camera 1 was fine
    off2 = _truth((*INSIDE[:2], (-3.0, 200.0), INSIDE[3]))
    assert loss_cause(_sighting(_det(1, "ok"), _det(2, "missing", lights=(INSIDE[3],))),
                      off2, SIZES) == "out_of_frame"
    # without ground truth (a real arm) a light off the frame looks hidden
    assert loss_cause(_sighting(_det(1, "missing", lights=()), ok), None,
                      SIZES) == "hidden_or_faint"
