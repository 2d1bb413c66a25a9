"""A recording is never overwritten, by any command that writes, `--force` or not: not
through a symbolic link, not under another name (an MCAP file named .rrd), not as the
command's own input. Each case runs the real command on a real recording and checks the
one line, exit code 2, and that the recording's bytes are what they were."""

from __future__ import annotations

import hashlib

import pytest
from typer.testing import CliRunner

from softarm_cli.cli import app

# one xdist worker for this module, so that its module fixture (rec) is built once,
# not once on each worker that draws one of its tests
pytestmark = pytest.mark.xdist_group("cli-overwrite")

runner = CliRunner()


@pytest.fixture(scope="module")
def rec(tmp_path_factory, train_run):
    return train_run(tmp_path_factory.mktemp("overwrite") / "run.mcap", 2,
                     "record.camera_frames=false")


def _digest(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _one_error(res) -> str:
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.exit_code == 2, res.output
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    assert "Traceback" not in res.stderr
    return lines[0]


def _victim(tmp_path, rec):
    victim = tmp_path / "victim.mcap"
    victim.write_bytes(rec.read_bytes())
    return victim


# name: (setup(tmp, rec, victim) -> args, words the line must hold)
def _link(tmp, victim, name):
    link = tmp / name
    link.parent.mkdir(parents=True, exist_ok=True)
    link.symlink_to(victim)
    return link


CASES = {
    "replay --save a link to a recording, --force": (
        lambda t, r, v: ["replay", str(r), "--save", str(_link(t, v, "trap.rrd")), "--force"],
        "is a recording"),
    "train --view save: a link to a recording, --force": (
        lambda t, r, v: ["train", "--steps", "1", "--out", str(t / "new.mcap"),
                         "--set", "record.camera_frames=false",
                         "--view", f"save:{_link(t, v, 'trap.rrd')}", "--force"],
        "is a recording"),
    "report --out with a figure linked to a recording": (
        lambda t, r, v: (_link(t, v, "rep/fig8-fine-moves.png"),
                         ["report", str(r), "--out", str(t / "rep")])[1],
        "is a recording"),
    "characterize --out a recording": (
        lambda t, r, v: ["characterize", "hysteresis", "--out", str(v)],
        "is a recording"),
    "characterize --out a link to a recording": (
        lambda t, r, v: ["characterize", "hysteresis", "--out", str(_link(t, v, "h.mcap"))],
        "is a recording"),
    "arm pose --out-dir with a frame linked to a recording": (
        lambda t, r, v: (_link(t, v, "pose/camera1.png"),
                         ["arm", "pose", "--pressures", "30,40", "--out-dir",
                          str(t / "pose")])[1],
        "is a recording"),
    "sweep report --plot a link to a recording": (
        lambda t, r, v: ["sweep", "report", str(_sweep_folder(t)), "--plot",
                         str(_link(t, v, "s.png"))],
        "is a recording"),
}


def _sweep_folder(tmp):
    """A folder with one real trial's recording (run here, without Dask)."""
    from softarm_cli.sweep.spec import load_spec
    from softarm_cli.sweep.trial import INCOMPLETE, run_trial

    (tmp / "spec.toml").write_text('seeds = [1]\n[session]\nsteps = 2\n[overrides]\n'
                                   '"record.camera_frames" = false\n[variants.paper]\n')
    (trial,) = load_spec(tmp / "spec.toml").trials()
    (tmp / "sweep" / INCOMPLETE).mkdir(parents=True)
    assert run_trial(trial, str(tmp / "sweep")).status == "done"
    return tmp / "sweep"


@pytest.mark.parametrize("case", list(CASES))
def test_no_writer_overwrites_a_recording(rec, tmp_path, case):
    victim = _victim(tmp_path, rec)
    before, rec_before = _digest(victim), _digest(rec)
    setup, words = CASES[case]
    args = setup(tmp_path, rec, victim)
    res = runner.invoke(app, args)
    line = _one_error(res)
    assert words in line and "never overwritten" in line, line
    assert _digest(victim) == before and _digest(rec) == rec_before
    assert not (tmp_path / "new.mcap").exists()


def test_replay_of_a_recording_named_rrd_does_not_overwrite_itself(rec, tmp_path,
                                                                   monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    weird = tmp_path / "weird.rrd"
    weird.write_bytes(rec.read_bytes())
    before = _digest(weird)
    for args in (["replay", str(weird), "--force"],
                 ["replay", str(weird), "--save", str(weird), "--force"]):
        line = _one_error(runner.invoke(app, args))
        assert "is the input of this command" in line, line
        assert _digest(weird) == before


def test_force_follows_no_link_to_another_kind_of_file(rec, tmp_path):
    notes = tmp_path / "notes.txt"
    notes.write_text("mine")
    link = tmp_path / "view.rrd"
    link.symlink_to(notes)
    line = _one_error(runner.invoke(app, ["replay", str(rec), "--save", str(link),
                                          "--force"]))
    assert "symbolic link" in line and "not a .rrd file" in line, line
    assert notes.read_text() == "mine"


def test_force_still_overwrites_an_rrd(rec, tmp_path):
    rrd = tmp_path / "view.rrd"
    rrd.write_bytes(b"an old view")
    res = runner.invoke(app, ["replay", str(rec), "--save", str(rrd), "--force"])
    assert res.exit_code == 0, res.output
    assert rrd.read_bytes()[:4] != b"an o"


def test_a_dangling_link_as_out_is_named_as_one(tmp_path):
    link = tmp_path / "run.mcap"
    link.symlink_to(tmp_path / "gone.mcap")
    line = _one_error(runner.invoke(app, ["train", "--steps", "1", "--out", str(link)]))
    assert "symbolic link" in line and "does not exist" in line, line
    assert not (tmp_path / "gone.mcap").exists()


def test_replay_save_to_an_mcap_name_says_save_wants_rrd(rec, tmp_path):
    line = _one_error(runner.invoke(app, ["replay", str(rec), "--save",
                                          str(tmp_path / "x.mcap")]))
    assert line.startswith("error: --save ") and "--view" not in line and ".rrd" in line
    assert not (tmp_path / "x.mcap").exists()
