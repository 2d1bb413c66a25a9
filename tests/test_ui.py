"""Where softarm's output goes (ui.py), on real `softarm` processes: the result (tables,
JSON, figure paths) on stdout, progress and messages on stderr; off a terminal plain
text at its full width (never cut at 80 columns, no bar), on one (a real pseudo-
terminal) rich tables and bars; a 60-step run's last window is labelled 50-59."""

from __future__ import annotations

import os
import pty
import subprocess
from pathlib import Path

import pytest

from softarm_cli import ui

# one xdist worker for this module, so that its module fixture (run60) is built once,
# not once on each worker that draws one of its tests
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("ui-run60")]
CUT = ("…", "...")  # what rich leaves where it cut a cell or a line


@pytest.fixture(scope="module")
def run60(tmp_path_factory, softarm_exe) -> tuple[Path, subprocess.CompletedProcess]:
    """A real 60-step `softarm train` (frames off) with a name longer than 80 columns,
    its stdout and stderr pipes."""
    folder = tmp_path_factory.mktemp("ui")
    run = folder / ("a-recording-whose-name-is-long-enough-to-need-more-than-eighty-"
                    "columns-train.mcap")
    res = subprocess.run([softarm_exe, "train", "--steps", "60", "--out", str(run),
                          "--set", "record.camera_frames=false"],
                         capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr
    return run, res


def test_train_prints_its_table_on_stdout_and_progress_on_stderr(run60):
    run, res = run60
    out = res.stdout.splitlines()
    assert out[0] == str(run) and len(out[0]) > 80  # the title, whole
    header = out[1]
    for col in ("steps", "mean fine", "max fine", "median final px", "median coarse px",
                "lost targets", "lost moves"):
        assert col in header, header
    assert [ln.split()[0] for ln in out[2:-1]] == ["0-49", "50-59"]  # not "50-99"
    assert out[-1] == f"done: steps 0..59 recorded to {run}"
    assert not any(c in res.stdout + res.stderr for c in CUT), res.stdout + res.stderr
    progress = [ln for ln in res.stderr.splitlines() if ln.startswith("train ")]
    assert len(progress) == 10 and progress[-1].startswith("train 60/60: tol "), res.stderr
    assert "median final px" not in res.stderr and "━" not in res.stderr


def test_report_into_a_file_holds_the_report(run60, tmp_path, softarm_exe):
    run, _ = run60
    with open(tmp_path / "report.txt", "w") as f:
        res = subprocess.run([softarm_exe, "report", str(run), "--out", str(tmp_path / "figs")],
                             stdout=f, stderr=subprocess.PIPE, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    text = (tmp_path / "report.txt").read_text()
    assert "median final px" in text and "compared with the paper" in text
    wrote = [ln[len("wrote "):] for ln in text.splitlines() if ln.startswith("wrote ")]
    assert len(wrote) >= 3 and all(Path(p).is_file() for p in wrote), text
    assert not any(c in text for c in CUT)
    assert "median final px" not in res.stderr and "wrote" not in res.stderr


def test_evaluate_table_on_stdout_progress_on_stderr(run60, softarm_exe):
    run, _ = run60
    res = subprocess.run([softarm_exe, "evaluate", str(run), "--targets", "2"],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith(f"evaluate {run} (target start)\n"), res.stdout
    assert "fine_moves.mean" in res.stdout and "fine_moves.mean" not in res.stderr
    assert [ln for ln in res.stderr.splitlines() if ln.startswith("evaluate ")][-1] \
        .startswith("evaluate 2/2: tol ")


def test_on_a_terminal_tables_and_bars_are_rich(run60, tmp_path, softarm_exe):
    """Through a real pseudo-terminal (both streams are it): boxes drawn by rich."""
    run, _ = run60
    pid, fd = pty.fork()
    if pid == 0:  # the child: softarm on the terminal
        os.execve(softarm_exe, [softarm_exe, "report", str(run), "--out", str(tmp_path / "f")],
                  {**os.environ, "COLUMNS": "200", "TERM": "xterm"})
    data = b""
    while True:
        try:
            chunk = os.read(fd, 65536)
        except OSError:  # EIO: the child closed the terminal
            break
        if not chunk:
            break
        data += chunk
    _, status = os.waitpid(pid, 0)
    text = data.decode(errors="replace")
    assert os.waitstatus_to_exitcode(status) == 0, text
    assert "┃" in text or "│" in text, text  # a rich table
    assert "median final px" in text


def test_plain_tables_keep_every_cell_whole():
    t = ui.Tabular("a title " * 20, ["measure", "a-variant-with-a-long-name (5)"],
                   [["last_window_median_final_error_px", "1.23 ± 0.456"]], note="n " * 60)
    lines = t.plain().splitlines()
    assert lines[0] == t.title
    assert lines[1].split() == ["measure", "a-variant-with-a-long-name", "(5)"]
    assert lines[2].startswith("last_window_median_final_error_px") and \
        lines[2].endswith("1.23 ± 0.456")
    assert len(lines[1]) == len(lines[2])  # right-aligned under its header
    assert lines[3] == t.note
