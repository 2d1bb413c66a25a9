"""`softarm report`'s active_neurons and the neural-map figure, from the recording alone:
the winner the report finds for each step is the neuron the session ranked first.

A real session on the simulator records to MCAP; beside the recorder, a small sink
asks the live network which neuron is nearest each target when the target is emitted
(before the step learns), which is what the coarse move ranks."""

from __future__ import annotations

import numpy as np

from softarm_cli.arm.sim import SimArm
from softarm_cli.config import dump_toml, load_config
from softarm_cli.record.events import FanOut, NeuralMapEvent, StepSummary, Target
from softarm_cli.record.reader import open_recording
from softarm_cli.record.writer import McapRecorder
from softarm_cli.report import MapUse, build_report
from softarm_cli.control.neural import build_map
from softarm_cli.sessions.position import PositionSession, train

STEPS = 14


class WinnerTap:
    """Records, for each step's (last) target, the neuron nearest it in the live network."""

    def __init__(self, net) -> None:
        self.net = net
        self.winners: dict[int, int] = {}

    def emit(self, event) -> None:
        if isinstance(event, Target):
            self.winners[event.step] = self.net.ranking(np.asarray(event.u)).winner

    def close(self) -> None:
        pass


def test_active_neurons_are_the_winners_the_session_ranked(tmp_path):
    cfg = load_config(None, ["tolerance.amplitude_px=0", "fine.max_moves=3"])
    rng = np.random.default_rng(cfg.run.seed)
    net = build_map(cfg, rng)
    tap = WinnerTap(net)
    path = tmp_path / "map.mcap"
    recorder = McapRecorder(path, dump_toml(cfg), {"kind": "test"})
    with SimArm(cfg, seed=cfg.run.seed) as arm:
        train(PositionSession(arm, net, cfg, FanOut(recorder, tap), rng), 0, STEPS)
    recorder.close()

    rec = open_recording(path)
    use = MapUse()
    for e in rec.events(kinds=(Target, StepSummary, NeuralMapEvent)):
        use.add(e)
    # step 0 ranked in the initial map, which is not recorded: no winner for it
    assert sorted(use.winners) == list(range(1, STEPS))
    assert use.winners == {t: w for t, w in tap.winners.items() if t >= 1}
    late = {tap.winners[t] for t in range(STEPS - 5, STEPS)}
    assert use.active(window=5)["active_neurons"] == len(late)
    assert use.active(window=5)["active_neurons_steps"] == {"from": STEPS - 5,
                                                             "to": STEPS - 1, "steps": 5}

    report = build_report(rec, tmp_path / "report")
    assert report["active_neurons"] == len(set(use.winners.values())) >= 1
    png = tmp_path / "report" / "neural-map.png"
    assert str(png) in report["figures"] and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_map_figure_draws_recorded_frames_beneath_the_neurons(tmp_path):
    from softarm_cli.report import draw_neural_map
    import cv2

    w = np.array([[100.0, 100.0, 200.0, 150.0], [300.0, 200.0, 250.0, 100.0]])
    edges = np.array([[0, 1]])
    dark, bright = np.zeros((350, 565), np.uint8), np.full((350, 565), 255, np.uint8)
    a = cv2.imread(str(draw_neural_map(w, edges, 3, tmp_path / "a", frames=[dark, dark],
                                       active=np.array([1]))), cv2.IMREAD_GRAYSCALE)
    b = cv2.imread(str(draw_neural_map(w, edges, 3, tmp_path / "b", frames=[bright, bright],
                                       active=np.array([1]))), cv2.IMREAD_GRAYSCALE)
    # the frame fills the axes: a dark frame makes the plot area dark, a bright one bright
    assert a.shape == b.shape and np.median(a) < 60 < 200 < np.median(b)
