"""Events <-> MCAP payloads: JSON messages and their JSON Schemas, camera frames (PNG,
or H.264 video through PyAV), npz network snapshots. Pure: no files, no clock.

The JSON side is driven by the dataclasses of ``events.py`` and their type hints, so a
field added there is written, read back and described in the schema without touching
this module (its description comes from ``FIELD_DOC``; ``tests/record`` checks that
every field has one).

Numbers: floats are written with Python's shortest exact repr, so they read back
bit-identical. JSON has no NaN or infinity; non-finite floats are written as the
strings "NaN", "Infinity" and "-Infinity" and turned back into floats on reading.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import types
from fractions import Fraction
import typing
from collections.abc import Callable
from functools import cache
from typing import Any

import cv2
import numpy as np

from softarm_cli.errors import RecordingError
from softarm_cli.record import events as ev

# --------------------------------------------------------------------------- JSON values

_NONFINITE = {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}


def _float_out(x: float) -> float | str:
    if math.isfinite(x):
        return x
    if math.isnan(x):
        return "NaN"
    return "Infinity" if x > 0 else "-Infinity"


def to_json_value(value):
    """A JSON-ready copy of ``value``: numpy scalars/arrays, tuples and dataclasses become
    Python numbers, lists and dicts; non-finite floats become strings (see module doc)."""
    if value is None or isinstance(value, (str, bool)):
        return value
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        return _float_out(float(value))
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "iub" or (value.dtype.kind == "f" and np.isfinite(value).all()):
            # already JSON-ready as Python numbers: the neural map's ~1600 values a step
            # would otherwise go through here one by one on the session's thread
            return value.tolist()
        return to_json_value(value.tolist())
    if isinstance(value, np.generic):
        return to_json_value(value.item())
    if isinstance(value, (tuple, list)):
        return [to_json_value(v) for v in value]
    if isinstance(value, dict):
        return {str(k): to_json_value(v) for k, v in value.items()}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_json_value(getattr(value, f.name)) for f in dataclasses.fields(value)}
    raise RecordingError(f"cannot record a value of type {type(value).__name__}; "
                         "events hold numbers, strings, tuples and numpy arrays")


def dumps(obj: dict) -> bytes:
    """Compact JSON bytes of an already JSON-ready dict (``allow_nan=False``: strict JSON)."""
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


@cache
def _hints(cls: type) -> dict:
    return typing.get_type_hints(cls, vars(ev))


def _is_optional(tp) -> tuple[bool, object]:
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(tp)) == 2:
            return True, args[0]
    return False, tp


def from_json_value(tp, value):
    """Rebuild a value of type ``tp`` (a type hint of events.py) from its JSON form."""
    return converter(tp)(value)


def _nullable(conv):
    def optional(v):
        return None if v is None else conv(v)
    return optional


def _strict(tp, conv):
    def required(v):
        if v is None:
            raise ValueError(f"null where {tp} is required")
        return conv(v)
    return required


@cache
def converter(tp) -> Callable[[Any], Any]:
    """A function JSON value -> value of type hint ``tp``, compiled once per hint (the
    reader calls it for every field of every message)."""
    optional, base = _is_optional(tp)
    if base is float:
        def conv(v):
            return _NONFINITE[v] if isinstance(v, str) else float(v)
    elif base in (bool, int, str):
        conv = base
    elif typing.get_origin(base) is tuple:
        args = typing.get_args(base)
        if len(args) == 2 and args[1] is Ellipsis:
            item = converter(args[0])

            def conv(v):
                return tuple([item(x) for x in v])
        else:
            items = [converter(a) for a in args]

            def conv(v):
                if len(v) != len(items):
                    raise ValueError(f"expected {len(items)} values, got {len(v)}")
                return tuple([c(x) for c, x in zip(items, v)])
    elif dataclasses.is_dataclass(base):
        def conv(v):
            return dataclass_from_json(base, v)
    else:
        raise ValueError(f"no JSON reading for type {tp}")
    return _nullable(conv) if optional else _strict(base, conv)


@cache
def _field_converters(cls: type) -> tuple[tuple[str, Callable[[Any], Any], bool], ...]:
    """(name, converter, optional) per JSON field; optional fields have a default, so
    recordings made before the field existed still read."""
    hints = _hints(cls)
    return tuple((f.name, converter(hints[f.name]),
                  f.default is not dataclasses.MISSING
                  or f.default_factory is not dataclasses.MISSING)
                 for f in dataclasses.fields(cls) if f.name not in _NOT_JSON.get(cls, ()))


def dataclass_from_json(cls: type, obj: dict, **given):
    """``cls(**fields)`` from a JSON object; ``given`` supplies the fields that are not
    in JSON (frames, arrays; see _NOT_JSON). Extra keys in ``obj`` are ignored; a
    missing key of a field with a default takes the default."""
    kwargs = {name: conv(obj[name]) for name, conv, optional in _field_converters(cls)
              if name not in given and (name in obj or not optional)}
    kwargs.update(given)
    return cls(**kwargs)


# ------------------------------------------------------------------ per-event JSON payloads

# Fields that are not plain JSON: frames travel as images, snapshot arrays as attachments.
_NOT_JSON = {ev.Observation: ("frames",), ev.NetworkSnapshot: ("arrays",),
             ev.NeuralMapEvent: ("w_px", "edges")}


def event_json(event, **extra) -> dict:
    """The JSON object of an event's message (Observation -> the LIGHTS message).
    ``extra`` adds fields that exist only in the file (e.g. ``frame_sequence``)."""
    skip = _NOT_JSON.get(type(event), ())
    out = {f.name: to_json_value(getattr(event, f.name))
           for f in dataclasses.fields(event) if f.name not in skip}
    if isinstance(event, ev.NeuralMapEvent):
        w = np.asarray(event.w_px, dtype=np.float64)
        e = np.asarray(event.edges)
        if w.ndim != 2 or e.size and (e.ndim != 2 or e.shape[1] != 2):
            raise RecordingError(f"NeuralMapEvent needs w_px (N, D) and edges (E, 2); got "
                                 f"{w.shape} and {e.shape}")
        out["w_px"] = to_json_value(w)
        out["edges"] = to_json_value(e.astype(np.int64).reshape(-1, 2))
        out["dim"] = int(w.shape[1])
    out.update(to_json_value(extra))
    return out


def event_from_json(cls: type, obj: dict, **given):
    """Rebuild an event of ``cls`` from its JSON message (``given``: frames for Observation)."""
    if cls is ev.NeuralMapEvent:
        dim = int(obj.get("dim", 4))
        w = np.asarray(obj["w_px"], dtype=np.float64).reshape(-1, dim)
        edges = np.asarray(obj["edges"], dtype=np.int64).reshape(-1, 2)
        given = {"w_px": w, "edges": edges, **given}
    return dataclass_from_json(cls, obj, **given)


# ------------------------------------------------------------------------- JSON Schemas

_COMMON_DOC = {
    "step": "learning step (one per target), from 0",
    "move": "index of the observation in the run, from 0, increasing over the whole run",
    "t_s": "arm clock at the event, s (the message's log_time is t_s * 1e9 ns)",
}

# class name -> field -> description with unit. Missing entries fail a test, not a run.
FIELD_DOC: dict[str, dict[str, str]] = {
    "Target": {
        "pressures_psi": "the target's pressures of joints 1-3 (joints 1-5 for a grasp target), "
                         "psi; never used for learning",
        "u": "lights' midpoint (x1, y1, x2, y2) in camera 1 and camera 2, px",
        "orientation": "unit 4-vector along the line between the two lights (both cameras)",
    },
    "Move": {
        "kind": '"coarse", "fine" or "extra"',
        "index": "0 for the coarse move, 1.. for the fine and extra moves of this target",
        "pressures_psi": "commanded pressures of joints 1-3 (joints 1-5 for a grasp move), psi",
        "dp_psi": "change from the previous command, the same joints, psi",
        "u": "observed position v after the move (x1, y1, x2, y2), px",
        "error_px": "max-norm |u_target - v|, px",
        "error_euclid_px": "Euclidean |u_target - v|, px",
        "tolerance_px": "tolerance tol(t) of eq. (13), px",
        "reached": "error_px <= tolerance_px (grasp moves: and orientation_error_px <= "
                   "orientation_tolerance_px)",
        "orientation": "grasp moves: unit 4-vector between the lights after the move; null "
                       "for position moves (also for the fields below)",
        "orientation_error_px": "grasp moves: orientation error, px: max_i |o_target,i - o_i| "
                                "times the target's light separation (4-norm over both "
                                "cameras): the light-to-light vector's error at the "
                                "target's length",
        "orientation_tolerance_px": "grasp moves: the orientation tolerance, px",
    },
    "PressureCommandEvent": {
        "pressures_psi": "pressures of all five joints after quantisation, psi",
        "counts": "the same pressures in drive-unit counts, one per joint",
    },
    "Observation": {
        "purpose": 'why the arm was observed: "target", "coarse", "fine", "extra", "pose", ...',
        "detections": "the lights found in each camera frame, camera 1 first",
        "u": "lights' midpoint (x1, y1, x2, y2), px; null when a detection failed",
        "orientation": "unit 4-vector between the lights; null when a detection failed",
        "settled": "the arm settled before the frames were taken (false: settle timeout)",
        "settle_s": "time the arm took to settle, s (arm clock)",
    },
    "LightDetection": {
        "camera": "camera number, 1 or 2",
        "status": '"ok", "missing", "merged" or "extra"',
        "lights_px": "centroids found (0, 1 or 2) as (x, y), sub-pixel, px",
        "areas_px": "area of each light's blob, px^2 (pixel count)",
    },
    "GroundTruthEvent": {
        "joint_angles_deg": "simulated joint angles, deg",
        "tube_temperature_c": "simulated rubber tube temperatures, degrees C",
        "lights_mm": "world position (x, y, z) of each light, mm",
        "gripper_mm": "world position (x, y, z) of the gripper, mm",
        "joint_positions_mm": "world positions of the mount, joints 2-4 and the wrist roll "
                              "body (the arm's chain), mm",
        "source": '"simulator" (the simulator\'s own state) or "encoders" (a real arm: joint '
                  'angles from its encoders, lights, gripper and chain by forward kinematics '
                  'of them, no temperatures)',
        "measured_pressures_psi": "tube-1 pressure per joint as the real arm's drives measured "
                                  "it, psi (empty for the simulator)",
    },
    "StepSummary": {
        "tolerance_px": "tolerance tol(t) of eq. (13) for this step, px",
        "coarse_error_px": "max-norm error after the coarse move, px",
        "final_error_px": "max-norm error after the last move, px",
        "final_error_euclid_px": "Euclidean error after the last move, px",
        "final_error_mm": (
            "gripper distance to the target from ground truth, mm; null without ground "
            "truth"),
        "fine_moves": "fine and extra moves made towards this target",
        "extra_moves": "extra moves among them",
        "capped": "stopped at the move cap without reaching the tolerance",
        "learning_rate": "learning rate e^{-sqrt(t)/gamma} of this step",
        "jacobian_updates": "Jacobian (A) updates made in this step",
        "mean_dw_px": "mean |delta w| over the updated neurons, px",
        "wall_s": "wall-clock time this step took, s",
        "targets_lost_out_of_frame": (
            "targets drawn for this step and thrown away because a light was outside a "
            "camera's image or cut by its edge (ground truth); null in recordings made before lost lights "
            "were counted (also for the fields below)"),
        "targets_lost_hidden_or_faint": (
            "targets thrown away because a light in the image was hidden by the arm or too "
            "faint to be found (vision: missing)"),
        "targets_lost_merged": "targets thrown away because the two lights overlapped in a "
                               "camera (vision: merged)",
        "targets_lost_extra": "targets thrown away because a camera saw more than two bright "
                              "regions (vision: extra)",
        "coarse_lost": (
            "coarse moves of this step after which the lights were lost; each gave up its "
            "reach and a new target was drawn for the same step"),
        "fine_lost": "fine and extra moves of this step after which the lights were lost "
                     "(each gave up its reach likewise)",
        "abandoned_fine_moves": "fine and extra moves made by the reaches given up (the "
                                "lost ones included); not in fine_moves",
        "orientation_tolerance_px": "grasp steps: orientation tolerance of this step, px; "
                                    "null for position steps (also for the fields below)",
        "orientation_coarse_error_px": "grasp steps: orientation error after the coarse "
                                       "move, px (see Move.orientation_error_px)",
        "orientation_error_px": "grasp steps: orientation error after the last move, px",
        "orientation_error_deg": "grasp steps: angle between the lights' line at the target "
                                 "and after the last move, from ground truth, deg (the roll "
                                 "error); null without ground truth",
        "orientation_learning_rate": "grasp steps: orientation learning rate e^{-t/gamma}",
    },
    "NeuralMapEvent": {
        "w_px": "neuron positions in visual space, one row (x1, y1, x2, y2) per neuron, px",
        "edges": "competitive Hebbian edges as pairs of neuron indices (rows of w_px)",
        "dim": "length of each w_px row (4)",
    },
    "Note": {
        "level": '"info" or "warning"',
        "text": "what a person should know",
    },
    "CylinderDetection": {
        "ok": "the cylinder was found in both cameras",
        "reason": 'empty when ok, else which camera failed and why',
        "status": 'per camera: "ok", "missing", "edge" (cut by the frame) or "occluded"',
        "centres_px": "per camera, the silhouette's centroid (x, y), px; NaN when not found",
        "axes": "per camera, unit image direction (dx, dy) of the silhouette's axis, dy <= 0",
        "outline1_px": "camera 1: convex hull of the silhouette, (x, y) px",
        "outline2_px": "camera 2: convex hull of the silhouette, (x, y) px",
        "centre_mm": "triangulated centre, world frame, mm; null when not found",
        "axis": "triangulated unit axis (upwards), world frame; null when not found",
        "residual_mm": "shortest distance between the two cameras' rays through the "
                       "centres, mm",
    },
    "CylinderTruth": {
        "label": '"placed", "knocked", "closed", "lifted", "held" or "removed"',
        "centre_mm": "the cylinder's centre, world frame, mm (ground truth)",
        "axis": "the cylinder's unit axis, world frame (ground truth)",
        "diameter_mm": "the cylinder's diameter, mm",
        "length_mm": "the cylinder's length, mm",
        "pads_touching": "whether finger pad 1 and finger pad 2 touch the cylinder",
    },
    "GripperCommand": {
        "closed": "true: the clamp's close valve opened; false: the gripper opened",
    },
    "GraspTrial": {
        "seed": "seed of the cylinder's placement",
        "reachable": "the workcell placed the cylinder inside the arm's reach",
        "success": "judged by the cameras (judged_by): in both, the cylinder rose at least "
                   "workcell.success_lift_mm, stayed between the fingers over the hold "
                   "(slip within workcell.judge_slip_mm) and left its stand clear",
        "cause": 'empty on success, else the first thing that failed',
        "lift_mm": "cylinder centre above its start after the hold, mm, triangulated from "
                   "the frames (NaN: not measured)",
        "slip_mm": "cylinder displacement relative to the lights over the hold, mm, from the "
                   "frames (the larger camera's, at the cylinder's depth)",
        "pads_touching": "whether finger pad 1 and 2 touch the cylinder after the hold "
                         "(ground truth; false, false where there is none)",
        "position_error_px": "max-norm position error after the last reach, px",
        "orientation_error_px": "orientation error after the last reach, px",
        "moves": "coarse, fine and extra moves of the trial's reaches",
        "detection_error_mm": "distance of the triangulated centre from the ground truth, mm",
        "wall_s": "wall-clock time the trial took, s",
        "judged_by": '"cameras" (success .. slip_mm from the frames alone) or "truth" '
                     '(recordings made before the cameras judged)',
        "mishap": 'a deliberate mishap ("knock", "drop", "beside") or empty',
        "redraws": "placements drawn again before this one because the plan could not use "
                   "them",
        "redraw_causes": 'why, e.g. "target unreachable x2"',
        "rise_px": "per camera, the silhouette's rise from the placed to the held frames "
                   "along the image of world up, px",
        "rise_needed_px": "per camera, workcell.success_lift_mm in px at the cylinder",
        "slip_px": "per camera, change of the silhouette's centre relative to the lights "
                   "over the hold, px",
        "slip_bound_px": "per camera, workcell.judge_slip_mm in px at the cylinder",
        "table_clear": "per camera, no cylinder left where it stood, after the hold",
        "truth_success": "the ground truth's judgement (both pads touch, lifted at least "
                         "workcell.success_lift_mm, slid at most workcell.judge_slip_mm); "
                         "null where there is no ground truth",
        "truth_cause": "the ground truth's cause, empty on success",
        "truth_lift_mm": "ground truth: cylinder centre above its start after the hold, mm",
        "truth_slip_mm": "ground truth: displacement relative to the gripper over the hold, mm",
    },
    "Measurement": {
        "kind": '"hysteresis", "relaxation", "drift", "workspace" or "repeatability"',
        "label": "the result's key (units in its name), e.g. angle_up_deg, extent_mm.x",
        "index": "the entry of a list (0 for a scalar)",
        "form": '"scalar", "list" (one number an entry) or "rows" (a row an entry)',
        "values": "the number, or the row of numbers",
    },
}

LIGHTS_EXTRA_DOC = {
    "frame_sequence": "MCAP sequence numbers of this observation's camera messages "
                      "(camera 1, camera 2), which share its log_time",
}

# What each channel's schema says about itself.
SCHEMA_INFO: dict[type, tuple[str, str]] = {
    ev.Target: ("softarm.Target", "A new target: the arm was sent to random pressures and "
                "its lights observed there."),
    ev.Move: ("softarm.Move", "One coarse, fine or extra move towards the target and what "
              "was observed after it."),
    ev.PressureCommandEvent: ("softarm.PressureCommand", "A pressure command sent to the arm "
                              "(all five joints, after quantisation)."),
    ev.Observation: ("softarm.Lights", "What vision made of both camera frames after the arm "
                     "settled; the frames themselves are on /camera1/image and /camera2/image "
                     "at the same log_time."),
    ev.GroundTruthEvent: ("softarm.GroundTruth", "GROUND TRUTH at an observation: the "
                          "simulator's state, or a real arm's encoders and measured pressures "
                          "(source). Never seen by the controller; for evaluation and reports "
                          "only."),
    ev.StepSummary: ("softarm.StepSummary", "The outcome of one learning step and its "
                     "learning statistics."),
    ev.NeuralMapEvent: ("softarm.NeuralMap", "The neural map's neuron positions and topology after "
                   "a learning step."),
    ev.Note: ("softarm.Note", "Something a person should know: a settle timeout, a failed "
              "detection, a cap."),
    ev.CylinderDetection: ("softarm.CylinderDetection", "The grasp demo's cylinder as vision "
                           "found it in both frames, and its triangulated pose."),
    ev.CylinderTruth: ("softarm.CylinderTruth", "GROUND TRUTH of the grasp demo's cylinder "
                       "(the simulator's state). Never seen by the controller."),
    ev.GripperCommand: ("softarm.GripperCommand", "The gripper's valves switched (closed or "
                        "open)."),
    ev.GraspTrial: ("softarm.GraspTrial", "The outcome of one trial of the grasp demo."),
    ev.Measurement: ("softarm.Measurement", "One value of a plant characterisation "
                     "(`softarm characterize`)."),
}

_FLOAT_NOTE = " (non-finite values are written as the strings \"NaN\", \"Infinity\", \"-Infinity\")"


def _type_schema(tp) -> dict:
    optional, tp = _is_optional(tp)
    if tp is float:
        s = {"type": "number"}
    elif tp is bool:
        s = {"type": "boolean"}
    elif tp is int:
        s = {"type": "integer"}
    elif tp is str:
        s = {"type": "string"}
    elif typing.get_origin(tp) is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            s = {"type": "array", "items": _type_schema(args[0])}
        elif len(set(args)) == 1:  # (x, y, z): one item type, fixed length
            s = {"type": "array", "items": _type_schema(args[0]),
                 "minItems": len(args), "maxItems": len(args)}
        else:
            s = {"type": "array", "prefixItems": [_type_schema(a) for a in args],
                 "items": False, "minItems": len(args), "maxItems": len(args)}
    elif dataclasses.is_dataclass(tp):
        s = _object_schema(tp)
    else:
        raise ValueError(f"no JSON Schema for type {tp}")
    if optional:
        s["type"] = [s["type"], "null"]
    return s


def _object_schema(cls: type, skip=(), extra: dict | None = None) -> dict:
    hints = _hints(cls)
    props = {}
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        s = _type_schema(hints[f.name])
        doc = _COMMON_DOC.get(f.name) or FIELD_DOC[cls.__name__][f.name]
        if '"number"' in json.dumps(s):
            doc += _FLOAT_NOTE
        s["description"] = doc
        props[f.name] = s
    props.update(extra or {})
    return {"type": "object", "properties": props, "required": list(props)}


def json_schema(cls: type) -> dict:
    """The JSON Schema (draft 2020-12) of the channel that carries events of ``cls``."""
    title, description = SCHEMA_INFO[cls]
    extra = {}
    skip = _NOT_JSON.get(cls, ())
    if cls is ev.Observation:
        extra["frame_sequence"] = {"type": "array", "items": {"type": "integer"},
                                   "description": LIGHTS_EXTRA_DOC["frame_sequence"]}
    if cls is ev.NeuralMapEvent:
        extra["w_px"] = {"type": "array", "items": {"type": "array", "items": {"type": "number"}},
                         "description": FIELD_DOC["NeuralMapEvent"]["w_px"]}
        extra["edges"] = {"type": "array", "items": {"type": "array", "items": {"type": "integer"},
                                                     "minItems": 2, "maxItems": 2},
                          "description": FIELD_DOC["NeuralMapEvent"]["edges"]}
        extra["dim"] = {"type": "integer", "description": FIELD_DOC["NeuralMapEvent"]["dim"]}
    schema = _object_schema(cls, skip=skip, extra=extra)
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title,
            "description": description, **schema}


# ------------------------------------------------------------------------- camera frames

# PNG without deflate ("stored") but with the SUB filter: 1.5-10x faster to encode than
# zlib level 1 (smooth vs. noisy frames), and the chunk's zstd then compresses the
# filtered rows to about half of what deflate gives. Lossless either way. The price:
# a reader that wants no frames still decompresses them with their chunk.
_PNG_PARAMS = [cv2.IMWRITE_PNG_COMPRESSION, 0]
if hasattr(cv2, "IMWRITE_PNG_FILTER"):
    _PNG_PARAMS += [cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_SUB]


def check_frame(frame: np.ndarray) -> np.ndarray:
    """``frame`` as a contiguous uint8 (H, W) or (H, W, 3) array; RecordingError otherwise."""
    frame = np.asarray(frame)
    if frame.dtype != np.uint8 or frame.ndim not in (2, 3):
        raise RecordingError(f"camera frames must be uint8 (H, W) or (H, W, 3); got "
                             f"{frame.dtype} {frame.shape}")
    return np.ascontiguousarray(frame)


def encode_png(frame: np.ndarray) -> bytes:
    """Lossless PNG of a uint8 (H, W) or (H, W, 3) frame. Blocks ~0.4 ms for 565x350
    (OpenCV releases the GIL meanwhile)."""
    frame = check_frame(frame)
    ok, buf = cv2.imencode(".png", frame, _PNG_PARAMS)
    if not ok:
        raise RecordingError(f"OpenCV could not PNG-encode a {frame.shape} frame")
    return buf.tobytes()


def decode_png(data: bytes) -> np.ndarray:
    """The uint8 frame of a PNG (or any image OpenCV reads), exactly as encoded."""
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise RecordingError("a camera frame in the recording is not a readable image")
    return img


# ------------------------------------------------------------------------ camera video

# H.264 for ``record.frames = "video"`` (docs/recording.md, "Camera topics"). Tuned on
# default-run frames with `softarm bench video`: at CRF 24 the lights found again in the
# decoded frames move 0.02-0.04 px at p99 (the bound is 0.1) for ~2 kB a frame; slower
# presets are larger and no closer. Tune zerolatency gives one packet out per frame in
# (no lookahead, no B-frames), so every observation is one message at its own log time.
VIDEO_FORMAT = "h264"
VIDEO_CRF = 24
VIDEO_PRESET = "ultrafast"
VIDEO_GOP = 250  # longest run of frames between keyframes; every step starts with one too
_NAL_IDR, _NAL_SPS, _NAL_PPS = 5, 7, 8


def nal_types(data: bytes) -> list[int]:
    """The NAL unit types of an H.264 Annex B access unit, in order (5 IDR slice, 1 other
    slice, 7 SPS, 8 PPS, 9 access unit delimiter, 6 SEI)."""
    out, i, n = [], 0, len(data)
    while True:
        i = data.find(b"\x00\x00\x01", i)
        if i < 0 or i + 3 >= n:
            return out
        out.append(data[i + 3] & 0x1F)
        i += 3


def is_keyframe(data: bytes) -> bool:
    """True when an H.264 Annex B access unit is an IDR picture with its SPS and PPS in
    band: a decoder can start at it with no earlier state."""
    types = nal_types(data)
    return _NAL_IDR in types and _NAL_SPS in types and _NAL_PPS in types


def _even(n: int) -> int:
    return n + (n & 1)


class VideoEncoder:
    """One camera's grey uint8 (H, W) frames -> H.264 Annex B access units, one per frame
    (libx264 through PyAV). 4:2:0 needs even sizes: an odd width or height is padded by
    repeating the last column or row (``crop`` gives the frame back); chroma is flat grey
    and the luma full range (0-255, flagged in the stream), so the grey values go in and
    out unchanged but for the codec's loss. Not thread-safe; blocks ~1 ms a frame.

    One picture is reused for every frame: its luma plane is written in place and its
    flat chroma planes are filled once (libx264 copies the picture in when it is sent,
    and a packet comes back for every frame, so nothing still reads it). Besides the
    encoding itself, which runs without the GIL, a frame then costs ~10 us of the GIL
    instead of ~150 us (padding, joining the planes, a new picture): on the recorder's
    writer thread that is time the session's own Python (the tube model between MuJoCo
    steps, the learning) would otherwise wait for."""

    def __init__(self, width: int, height: int, *, crf: int = VIDEO_CRF,
                 preset: str = VIDEO_PRESET, gop: int = VIDEO_GOP, threads: int = 1) -> None:
        import av

        self.width, self.height = int(width), int(height)
        w, h = _even(self.width), _even(self.height)
        ctx = av.CodecContext.create("libx264", "w")
        ctx.width, ctx.height, ctx.pix_fmt = w, h, "yuv420p"
        ctx.time_base = Fraction(1, 1000)
        ctx.framerate = Fraction(10, 1)
        ctx.gop_size = int(gop)
        ctx.max_b_frames = 0
        ctx.thread_count = int(threads)
        ctx.color_range = 2  # AVCOL_RANGE_JPEG: full-range luma, grey values as they are
        ctx.options = {"preset": preset, "tune": "zerolatency", "crf": str(int(crf)),
                       "forced-idr": "1", "x264-params": "bframes=0:repeat-headers=1"}
        ctx.open()
        self._ctx = ctx
        self._av = av
        self._picture = av.VideoFrame(w, h, "yuv420p")
        self._picture.color_range = 2
        for plane in self._picture.planes[1:]:
            np.frombuffer(plane, np.uint8)[:] = 128  # flat chroma: grey
        luma = self._picture.planes[0]
        # the luma plane's rows are line_size bytes apart (aligned); the view is w x h
        self._luma = np.frombuffer(luma, np.uint8).reshape(h, luma.line_size)[:, :w]
        self._count = 0

    def encode(self, frame: np.ndarray, keyframe: bool = False) -> bytes:
        """The access unit of one frame; ``keyframe`` forces an IDR picture (with SPS and
        PPS). The first frame is always one. RecordingError for a frame of another size
        or kind, or when the encoder holds a frame back (it must not, with zerolatency)."""
        frame = np.asarray(frame)
        if frame.dtype != np.uint8 or frame.shape != (self.height, self.width):
            raise RecordingError(f"video frames of this camera are uint8 ({self.height}, "
                                 f"{self.width}); got {frame.dtype} {frame.shape} "
                                 "(record.frames = \"png\" stores other frames)")
        h, w = frame.shape
        luma = self._luma
        luma[:h, :w] = frame
        if w != luma.shape[1]:  # odd width: the last column repeated
            luma[:h, w] = frame[:, w - 1]
        if h != luma.shape[0]:  # odd height: the last row repeated
            luma[h] = luma[h - 1]
        vf = self._picture
        vf.pts = self._count
        types = self._av.video.frame.PictureType
        vf.pict_type = types.I if keyframe or self._count == 0 else types.NONE
        self._count += 1
        packets = self._ctx.encode(vf)
        if len(packets) != 1:
            raise RecordingError(f"the H.264 encoder gave {len(packets)} packets for one "
                                 "frame; it must give exactly one (tune zerolatency)")
        return bytes(packets[0])


class VideoDecoder:
    """One camera's H.264 Annex B access units -> grey uint8 (H, W) frames (the luma,
    cropped to ``width`` x ``height`` when given: the encoder's padding goes). Decoding
    must start at a keyframe (:func:`is_keyframe`); after a gap in the stream call
    :meth:`reset` and feed from the next keyframe. Blocks ~1 ms a frame."""

    def __init__(self, width: int | None = None, height: int | None = None) -> None:
        self.width, self.height = width, height
        self.reset()

    def reset(self) -> None:
        """Forget all decoder state: the next access unit must be a keyframe."""
        import av

        self._ctx = av.CodecContext.create("h264", "r")
        self._ctx.thread_count = 1  # frame threads would hold frames back
        self._av = av

    def decode(self, data: bytes) -> np.ndarray:
        """The frame of one access unit (RecordingError when it does not decode to one)."""
        try:
            frames = self._ctx.decode(self._av.Packet(data))
        except self._av.error.FFmpegError as exc:
            raise RecordingError(f"a camera video frame does not decode ({exc})") from None
        if len(frames) != 1:
            raise RecordingError(f"a camera video message decoded to {len(frames)} frames, "
                                 "not one")
        plane = frames[0].planes[0]
        h, w = frames[0].height, frames[0].width
        y = np.frombuffer(plane, np.uint8).reshape(h, plane.line_size)[:, :w]
        return np.array(y[:self.height or h, :self.width or w])


class VideoUnit(bytes):
    """An H.264 access unit as read from a recording (``events(encoded_frames=True)``):
    the bytes themselves, plus ``chain``, the units of its camera from the last keyframe
    up to it (empty for a keyframe), and the frame's true ``width`` and ``height`` (px),
    so that :func:`decode_frame` can decode this one frame later on its own."""

    chain: tuple[bytes, ...]
    width: int | None
    height: int | None

    def __new__(cls, data: bytes, chain: tuple[bytes, ...] = (), width: int | None = None,
                height: int | None = None) -> "VideoUnit":
        unit = super().__new__(cls, data)
        unit.chain, unit.width, unit.height = tuple(chain), width, height
        return unit


def decode_frame(data: bytes) -> np.ndarray:
    """The uint8 frame of one encoded camera frame as an encoded read gives it: a PNG, a
    :class:`VideoUnit` (decoded from its keyframe on; blocks ~1 ms a unit) or a bare
    H.264 keyframe. RecordingError when it does not decode."""
    if bytes(data[:8]) == b"\x89PNG\r\n\x1a\n":
        return decode_png(data)
    chain = getattr(data, "chain", ())
    dec = VideoDecoder(getattr(data, "width", None), getattr(data, "height", None))
    for unit in chain:
        dec.decode(unit)
    return dec.decode(bytes(data))


# ------------------------------------------------------------------------ snapshots (npz)

SNAPSHOT_META_KEY = "__softarm__"  # JSON {step, move, t_s, final, sequence} inside the npz


def encode_snapshot(snap: ev.NetworkSnapshot, sequence: int) -> bytes:
    """``np.savez`` bytes of the snapshot's arrays plus its step/move/t_s under
    SNAPSHOT_META_KEY. Object arrays are refused (they would need pickle)."""
    arrays = {}
    for name, value in snap.arrays.items():
        if not isinstance(name, str) or name == SNAPSHOT_META_KEY:
            raise RecordingError(f"network snapshot array name {name!r} is not allowed; "
                                 f"use strings other than {SNAPSHOT_META_KEY!r}")
        a = np.asarray(value)
        if a.dtype == object:
            raise RecordingError(f"network snapshot array {name!r} has dtype object; "
                                 "snapshots hold numeric, bool or string arrays only")
        arrays[name] = a
    meta = {"step": int(snap.step), "move": int(snap.move), "t_s": to_json_value(float(snap.t_s)),
            "final": bool(snap.final), "sequence": int(sequence)}
    buf = io.BytesIO()
    np.savez(buf, allow_pickle=False, **arrays, **{SNAPSHOT_META_KEY: np.array(json.dumps(meta))})
    return buf.getvalue()


def snapshot_meta(data: bytes) -> dict:
    """The {step, move, t_s, final, sequence} stored in a snapshot attachment."""
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        if SNAPSHOT_META_KEY not in z.files:
            raise RecordingError("a network snapshot attachment lacks its step record "
                                 "(not written by softarm)")
        return json.loads(str(z[SNAPSHOT_META_KEY]))


def decode_snapshot(data: bytes) -> ev.NetworkSnapshot:
    """The NetworkSnapshot of an attachment written by ``encode_snapshot``."""
    meta = snapshot_meta(data)
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if k != SNAPSHOT_META_KEY}
    return ev.NetworkSnapshot(step=int(meta["step"]), move=int(meta["move"]),
                              t_s=from_json_value(float, meta["t_s"]), arrays=arrays,
                              final=bool(meta["final"]))
