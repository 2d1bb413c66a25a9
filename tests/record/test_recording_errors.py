"""Bad input to open_recording and the Recording accessors: one-line RecordingErrors."""

from __future__ import annotations

import pytest
from mcap.writer import Writer

from softarm_cli.errors import RecordingError
from softarm_cli.record import events as ev
from softarm_cli.record.reader import open_recording
from softarm_cli.record.writer import McapRecorder


def _one_line(exc_info) -> str:
    msg = str(exc_info.value)
    assert "\n" not in msg and msg
    return msg


def test_missing_file(tmp_path):
    with pytest.raises(RecordingError) as e:
        open_recording(tmp_path / "nope.mcap")
    assert "does not exist" in _one_line(e)


def test_directory(tmp_path):
    with pytest.raises(RecordingError) as e:
        open_recording(tmp_path)
    assert "not a file" in _one_line(e)


def test_text_file(tmp_path):
    p = tmp_path / "notes.mcap"
    p.write_text("these are not the bytes you are looking for\n" * 10)
    with pytest.raises(RecordingError) as e:
        open_recording(p)
    assert "not an MCAP file" in _one_line(e)


def test_empty_file(tmp_path):
    p = tmp_path / "empty.mcap"
    p.write_bytes(b"")
    with pytest.raises(RecordingError) as e:
        open_recording(p)
    assert "empty" in _one_line(e)


def test_magic_only(tmp_path):
    p = tmp_path / "magic.mcap"
    p.write_bytes(b"\x89MCAP0\r\n")
    with pytest.raises(RecordingError) as e:
        open_recording(p)
    assert "no readable messages" in _one_line(e)


def test_finished_file_without_messages(tmp_path):
    p = tmp_path / "nothing.mcap"
    McapRecorder(p, "a = 1", {}).close()
    with pytest.raises(RecordingError) as e:
        open_recording(p)
    assert "no readable messages" in _one_line(e)


def test_recording_without_snapshot(tmp_path):
    p = tmp_path / "nosnap.mcap"
    with McapRecorder(p, "a = 1", {}) as rec:
        rec.emit(ev.Note(0, 0, 1.0, "info", "no network here"))
    r = open_recording(p)
    assert r.snapshots() == []
    for which in ("final", "last", 0):
        with pytest.raises(RecordingError) as e:
            r.load_snapshot(which)
        assert "has no network snapshot" in _one_line(e)


def test_foreign_mcap_without_config(tmp_path):
    """An MCAP file that softarm did not write: it opens, but has no config."""
    p = tmp_path / "foreign.mcap"
    with open(p, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("x", "jsonschema", b"{}")
        cid = w.register_channel("/other", "json", sid)
        w.add_message(cid, log_time=5, publish_time=5, data=b"{}")
        w.finish()
    r = open_recording(p)
    assert r.message_counts == {"/other": 1}
    assert list(r.events()) == []  # nothing of ours in it
    assert r.run_info == {}
    with pytest.raises(RecordingError) as e:
        r.config_toml  # noqa: B018 - the property raises
    assert "no config record" in _one_line(e)
