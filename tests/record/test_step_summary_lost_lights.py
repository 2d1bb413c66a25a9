"""The step summary's lost-light fields: written and read back through a real MCAP file,
described in the schema, and absent from recordings made before they existed, which
still read (the fields are then None and the report says the counts are unknown)."""

from __future__ import annotations

import dataclasses
import json

from softarm_cli.record import codec
from softarm_cli.record import events as ev
from softarm_cli.record.reader import open_recording
from softarm_cli.record.writer import McapRecorder
from softarm_cli.report import lost_lights, step_table, windows

NEW = ("targets_lost_out_of_frame", "targets_lost_hidden_or_faint", "targets_lost_merged",
       "targets_lost_extra", "coarse_lost", "fine_lost", "abandoned_fine_moves")


def _summary(step: int, **lost) -> ev.StepSummary:
    return ev.StepSummary(step=step, move=3 * step, t_s=float(step), tolerance_px=1.5,
                          coarse_error_px=4.0, final_error_px=1.0, final_error_euclid_px=1.2,
                          final_error_mm=3.0, fine_moves=2, extra_moves=0, capped=False,
                          learning_rate=0.5, jacobian_updates=2, mean_dw_px=0.1, wall_s=0.05,
                          **lost)


def test_lost_light_fields_round_trip_through_mcap(tmp_path):
    counted = _summary(0, targets_lost_out_of_frame=2, targets_lost_hidden_or_faint=1,
                       targets_lost_merged=0, targets_lost_extra=0, coarse_lost=1, fine_lost=0,
                       abandoned_fine_moves=0)
    path = tmp_path / "lost.mcap"
    rec = McapRecorder(path, "", {"kind": "test"})
    rec.emit(counted)
    rec.close()
    back = list(open_recording(path).events(kinds=(ev.StepSummary,)))
    assert back == [counted]
    schema = codec.json_schema(ev.StepSummary)["properties"]
    for name in NEW:
        assert schema[name]["type"] == ["integer", "null"] and schema[name]["description"]


def test_a_summary_recorded_before_the_counts_reads_with_none():
    old = codec.event_json(_summary(4))
    for name in NEW:
        old.pop(name)
    back = codec.event_from_json(ev.StepSummary, json.loads(codec.dumps(old)))
    assert all(getattr(back, name) is None for name in NEW)
    assert dataclasses.replace(back) == _summary(4)
    table = step_table([back])
    assert lost_lights(table) is None
    assert windows(table)[0]["lost_targets"] is None


def test_rates_count_only_the_steps_that_counted():
    counted = _summary(1, targets_lost_out_of_frame=1, targets_lost_hidden_or_faint=0,
                       targets_lost_merged=1, targets_lost_extra=0, coarse_lost=0, fine_lost=1,
                       abandoned_fine_moves=3)
    lost = lost_lights(step_table([_summary(0), counted]))
    # one step: its target, one more for the reach given up, two thrown away
    assert lost["steps"] == 1 and lost["targets_drawn"] == 4
    assert lost["targets_lost"] == {"out_of_frame": 1, "hidden_or_faint": 0, "merged": 1,
                                    "extra": 0, "total": 2}
    assert lost["targets_lost_fraction"]["total"] == 0.5
    assert lost["coarse_moves"] == 2 and lost["coarse_lost_fraction"] == 0.0
    assert lost["fine_moves"] == 2 + 3 and lost["fine_lost_fraction"] == 1 / 5
    assert lost["moves_lost_fraction"] == 1 / 7
