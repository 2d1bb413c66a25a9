"""The file as other tools see it: the plain mcap reader with the protobuf decoder,
JSON messages against their own JSON Schemas, Rerun's `rerun mcap check`, and the
documentation naming every topic and field."""

from __future__ import annotations

import json
import os
import re
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from softarm_cli.record import codec, topics
from softarm_cli.record import events as ev
from softarm_cli.record.writer import JSON_TOPICS
from softarm_cli.viz.view import rerun_executable

DOCS = Path(__file__).resolve().parents[2] / "docs" / "recording.md"


def test_camera_channels_are_foxglove_compressed_image(run_file, run_events):
    observations = [e for e in run_events if isinstance(e, ev.Observation)]
    with open(run_file, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        seen = {t: 0 for t in topics.CAMERA_TOPICS}
        for schema, channel, message, img in reader.iter_decoded_messages(
                topics=list(topics.CAMERA_TOPICS)):
            assert schema.name == "foxglove.CompressedImage" and schema.encoding == "protobuf"
            assert channel.message_encoding == "protobuf"
            assert img.DESCRIPTOR.full_name == CompressedImage.DESCRIPTOR.full_name
            # ... and the foxglove_schemas_protobuf class reads the same bytes
            direct = CompressedImage.FromString(message.data)
            assert direct.data == img.data and direct.frame_id == img.frame_id
            cam = topics.CAMERA_TOPICS.index(channel.topic)
            obs = observations[seen[channel.topic]]
            seen[channel.topic] += 1
            assert img.frame_id == f"camera{cam + 1}" and img.format == "png"
            assert img.timestamp.ToNanoseconds() == int(obs.t_s * 1e9) == message.log_time
            png = cv2.imdecode(np.frombuffer(img.data, np.uint8), cv2.IMREAD_UNCHANGED)
            assert np.array_equal(png, obs.frames[cam])
    assert seen == {t: len(observations) for t in topics.CAMERA_TOPICS}


def _check(schema: dict, value, where: str):
    """A small JSON Schema check of the keywords our schemas use."""
    types = schema.get("type")
    types = [types] if isinstance(types, str) else (types or [])
    kinds = {"object": dict, "array": list, "string": str, "boolean": bool, "null": type(None)}
    ok = any((t == "number" and isinstance(value, (int, float)) and not isinstance(value, bool))
             or (t == "integer" and isinstance(value, int) and not isinstance(value, bool))
             or (t in kinds and isinstance(value, kinds[t]))
             # non-finite floats are documented as these strings
             or (t == "number" and value in ("NaN", "Infinity", "-Infinity"))
             for t in types)
    assert ok, f"{where}: {value!r} is not {types}"
    if isinstance(value, dict):
        assert set(schema["required"]) <= value.keys(), f"{where}: missing keys"
        assert value.keys() <= schema["properties"].keys(), f"{where}: unknown keys"
        for k, v in value.items():
            _check(schema["properties"][k], v, f"{where}.{k}")
    if isinstance(value, list):
        assert schema.get("minItems", 0) <= len(value) <= schema.get("maxItems", 1 << 30), where
        for i, v in enumerate(value):
            _check(schema["items"], v, f"{where}[{i}]")


def test_json_channels_follow_their_schemas_and_the_arm_clock(run_file, run_events):
    topic_counts = {}
    with open(run_file, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.topic in topics.CAMERA_TOPICS:
                continue
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
            s = json.loads(schema.data)
            obj = json.loads(message.data)
            _check(s, obj, channel.topic)
            assert isinstance(obj["step"], int) and isinstance(obj["move"], int)
            t = codec.from_json_value(float, obj["t_s"])
            assert message.log_time == message.publish_time == int(t * 1e9)
            topic_counts[channel.topic] = topic_counts.get(channel.topic, 0) + 1
    for cls, topic in JSON_TOPICS.items():
        assert topic_counts.get(topic, 0) == sum(isinstance(e, cls) for e in run_events), topic


def test_ground_truth_schema_says_it_is_never_seen_by_the_controller():
    s = codec.json_schema(ev.GroundTruthEvent)
    assert "GroundTruth" in s["title"]
    assert "never seen by the controller" in s["description"].lower()


def test_sequences_are_the_emit_order(run_file):
    with open(run_file, "rb") as f:
        seqs = [m.sequence for _s, _c, m in make_reader(f).iter_messages(log_time_order=False)]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)


def test_snapshot_attachments(run_file, run_events):
    snaps = [e for e in run_events if isinstance(e, ev.NetworkSnapshot)]
    with open(run_file, "rb") as f:
        atts = list(make_reader(f).iter_attachments())
    assert [a.media_type for a in atts] == ["application/x-npz"] * len(snaps)
    assert [a.log_time for a in atts] == [int(s.t_s * 1e9) for s in snaps]
    assert atts[-1].name == topics.FINAL_SNAPSHOT
    assert atts[0].name == f"{topics.SNAPSHOT_ATTACHMENT_PREFIX}{snaps[0].step:06d}.npz"


@pytest.fixture(scope="module")
def rerun_exe() -> str:
    """The `rerun` of this interpreter's environment (rerun-sdk installs it). Missing, the
    test skips on a developer's machine and fails in CI (CI=true), where it must run."""
    exe = rerun_executable()
    if exe is None:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail("CI: the `rerun` program of rerun-sdk is missing from this environment")
        pytest.skip("the `rerun` program (rerun-sdk) is not in this environment")
    return exe


def test_rerun_mcap_check_passes(run_file, rerun_exe):
    out = subprocess.run([rerun_exe, "mcap", "check", str(run_file)], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    rows = [ln.split() for ln in out.stdout.splitlines()
            if re.match(r"^\S+\s+\d+\s+\d+\s+/", ln)]
    # a training run: every topic but the grasp demo's and characterize's has messages
    assert {r[3] for r in rows} == set(topics.CAMERA_TOPICS) | {
        t for t in JSON_TOPICS.values() if t not in (*topics.DEMO_TOPICS, topics.MEASUREMENT)}
    assert all(r[0] == "ok" for r in rows), out.stdout


def test_docs_name_every_topic_and_field():
    text = DOCS.read_text()
    for name in (*topics.CAMERA_TOPICS, *JSON_TOPICS.values(), topics.META_RUN,
                 topics.META_CONFIG, topics.SNAPSHOT_ATTACHMENT_PREFIX, topics.FINAL_SNAPSHOT):
        assert f"`{name}" in text, name
    for cls in JSON_TOPICS:
        for field in codec.json_schema(cls)["properties"]:
            assert f"`{field}`" in text, f"{cls.__name__}.{field}"
