"""The paper's pause as an experiment: `softarm train --resume RUN --at-step N --rest-s S`
continues from the snapshot before step N on an arm rebuilt to the state it had there,
reaches for the same targets as RUN, and `softarm report --compare` sets the two side
by side. Short real runs on the simulator, read back from their MCAP files."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from softarm_cli.cli import app
from softarm_cli.config import Config
from softarm_cli.record.events import (GroundTruthEvent, Move, Note, PressureCommandEvent,
                                       StepSummary, Target)
from softarm_cli.record.reader import open_recording

# four short training runs, one after another; one xdist worker for this module, so
# that its module fixture (runs) is built once, not once on each worker that draws one
# of its tests
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("resume")]

runner = CliRunner()
STEPS, EVERY, AT = 18, 6, 6
# fine moves from the first step (the floor tolerance), few of them
SETTINGS = ["tolerance.amplitude_px=0", "fine.max_moves=4", f"run.snapshot_every={EVERY}"]
# The replay rebuilds the plant, not the cameras' sensor noise: that is drawn per frame
# and the replay takes none, so with noise the resumed run's frames (and all that
# follows from them) differ. Off here, where the cameras have it, so that "the same
# arm" can be checked bit for bit.
if "ccd" in {f.name for f in dataclasses.fields(Config)}:
    SETTINGS.append("ccd.enabled=false")


def _invoke(*args: str):
    res = runner.invoke(app, list(args))
    assert res.exit_code == 0, res.output + str(res.exception)
    return res


def _by_step(path, cls) -> dict[int, list]:
    out: dict[int, list] = {}
    for e in open_recording(path).events(kinds=(cls,)):
        out.setdefault(e.step, []).append(e)
    return out


def _summaries(path) -> dict[int, StepSummary]:
    return {s.step: dataclasses.replace(s, wall_s=0.0)
            for s in open_recording(path).events(kinds=(StepSummary,))}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("resume")
    original, same, rested = d / "original.mcap", d / "same.mcap", d / "rested.mcap"
    sets = [a for s in SETTINGS for a in ("--set", s)]
    _invoke("train", "--steps", str(STEPS), "--out", str(original), *sets)
    _invoke("train", "--resume", str(original), "--at-step", str(AT), "--steps", str(STEPS),
            "--out", str(same))
    _invoke("train", "--resume", str(original), "--at-step", str(AT), "--steps", str(STEPS),
            "--rest-s", "3600", "--out", str(rested))
    return {"original": original, "same": same, "rested": rested, "dir": d}


def test_without_rest_the_resumed_run_repeats_the_original_exactly(runs):
    a, b = _summaries(runs["original"]), _summaries(runs["same"])
    assert sorted(b) == list(range(AT, STEPS))
    assert sum(a[t].fine_moves for t in b) > 0  # the steps made fine moves
    # the arm rebuilt by replaying the commands is the original arm: every step repeats
    assert [b[t] for t in sorted(b)] == [a[t] for t in sorted(b)]
    ga, gb = _by_step(runs["original"], GroundTruthEvent), _by_step(runs["same"], GroundTruthEvent)
    assert ga[AT][0] == gb[AT][0]  # joint angles, temperatures and clock of the first look
    moves_a = [m for m in open_recording(runs["original"]).events(kinds=(Move,)) if m.step >= AT]
    assert list(open_recording(runs["same"]).events(kinds=(Move,))) == moves_a
    rec = open_recording(runs["same"])
    notes = [n.text for n in rec.events(kinds=(Note,)) if n.level == "info"]
    assert any("rebuilt the arm's state at step 6" in n for n in notes), notes
    assert rec.run_info["resumed_at_step"] == str(AT) and rec.run_info["rest_s"] == "0.0"


def _lost(s: StepSummary) -> tuple:
    return (s.targets_lost_out_of_frame, s.targets_lost_hidden_or_faint, s.targets_lost_merged,
            s.targets_lost_extra, s.coarse_lost, s.fine_lost)


def _drawn_for(cfg, step: int, n: int = 20) -> np.ndarray:
    """The first n target pressures step ``step`` draws, quantised as the arm sends them."""
    from softarm_cli.sessions.position import draw_pressures, target_generator

    rng = target_generator(cfg.run.seed, step)
    lsb = cfg.arm.pressure_max_psi / (2 ** cfg.arm.pressure_bits - 1)
    return np.array([np.rint(draw_pressures(cfg, rng) / lsb) * lsb for _ in range(n)])


def test_after_an_hours_rest_the_same_targets_on_a_changed_arm(runs):
    from softarm_cli.config import config_from_toml

    cfg = config_from_toml(open_recording(runs["original"]).config_toml)
    ta, tr = _by_step(runs["original"], Target), _by_step(runs["rested"], Target)
    sa, sr = _summaries(runs["original"]), _summaries(runs["rested"])
    assert sorted(tr) == list(range(AT, STEPS))
    # Both runs draw each step's targets from the same per-step sequence: a step's
    # target is the first draw whose lights were seen. Where the rested arm hides a
    # light the original showed (or the other way round), that step takes a later
    # draw of the same sequence and the next step is the same again.
    alike = 0
    for t in tr:
        for targets, s in ((ta[t], sa[t]), (tr[t], sr[t])):
            if s.coarse_lost + s.fine_lost == 0:  # one reach: its target's place is known
                thrown = (s.targets_lost_out_of_frame + s.targets_lost_hidden_or_faint
                          + s.targets_lost_merged + s.targets_lost_extra)
                assert len(targets) == 1
                assert np.allclose(targets[0].pressures_psi, _drawn_for(cfg, t)[thrown],
                                   atol=1e-9), t
        if _lost(sa[t]) == _lost(sr[t]):  # the same draws thrown away: the same target
            assert ta[t][-1].pressures_psi == tr[t][-1].pressures_psi, t
            alike += 1
    assert alike >= len(tr) // 2, alike  # the check above was not vacuous
    # the hour passed on the arm's clock before the first resumed step's first command ...
    ca, cr = _by_step(runs["original"], PressureCommandEvent), _by_step(runs["rested"],
                                                                        PressureCommandEvent)
    assert cr[AT][0].t_s - ca[AT][0].t_s == pytest.approx(3600.0, abs=0.01)
    # ... and changed the arm: the same pressures put the lights elsewhere
    shift = [np.abs(np.subtract(tr[t][-1].u, ta[t][-1].u)).max() for t in tr]
    assert min(shift[:3]) > 0.05, shift
    gr = _by_step(runs["rested"], GroundTruthEvent)
    ga = _by_step(runs["original"], GroundTruthEvent)
    # the tubes cooled over the hour
    assert max(gr[AT][0].tube_temperature_c) < max(ga[AT][0].tube_temperature_c)


def test_report_compare_sets_the_runs_side_by_side(runs, tmp_path):
    res = _invoke("report", str(runs["same"]), "--compare", str(runs["original"]),
                  "--out", str(tmp_path), "--json")
    comp = json.loads(res.stdout)["comparison"]
    assert comp["resume_step"] == AT
    assert comp["shared_steps"] == {"from": AT, "to": STEPS - 1, "steps": STEPS - AT}
    assert comp["same_targets_fraction"] == 1.0
    # identical runs: the same statistics, ratio exactly one
    assert comp["first_steps"]["run"] == comp["first_steps"]["compare"]
    a = _summaries(runs["original"])
    assert comp["first_steps"]["compare"]["mean_fine_moves"] == pytest.approx(
        np.mean([a[t].fine_moves for t in range(AT, STEPS)]))
    assert comp["first_steps"]["mean_fine_moves_ratio"] == 1.0
    png = tmp_path / "compare-fine-moves.png"
    assert comp["figure"] == str(png) and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    res = _invoke("report", str(runs["rested"]), "--compare", str(runs["original"]),
                  "--out", str(tmp_path / "rested"), "--json")
    comp = json.loads(res.stdout)["comparison"]
    assert comp["rest_s"] == 3600.0
    r = _summaries(runs["rested"])
    assert comp["first_steps"]["run"]["mean_fine_moves"] == pytest.approx(
        np.mean([r[t].fine_moves for t in range(AT, STEPS)]))
    assert comp["first_steps"]["run"] != comp["first_steps"]["compare"]


def test_a_resumed_run_resumes_again_with_its_whole_history(runs):
    # "same" was resumed from "original" at AT; resuming it at 2 * AT must rebuild the
    # arm from both files and again repeat the original exactly
    again = runs["dir"] / "again.mcap"
    _invoke("train", "--resume", str(runs["same"]), "--at-step", str(2 * AT), "--steps",
            str(STEPS), "--out", str(again))
    a, c = _summaries(runs["original"]), _summaries(again)
    assert sorted(c) == list(range(2 * AT, STEPS))
    assert [c[t] for t in sorted(c)] == [a[t] for t in sorted(c)]


def test_a_step_without_snapshot_is_refused_naming_those_with_one(runs):
    res = runner.invoke(app, ["train", "--resume", str(runs["original"]), "--at-step", "5",
                              "--out", str(runs["dir"] / "never.mcap")])
    assert res.exit_code == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "--at-step 5" in lines[0] and "6, 12, 18" in lines[0], lines
    assert not (runs["dir"] / "never.mcap").exists()
