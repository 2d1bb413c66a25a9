"""Read an .rrd file back into plain Python: which entities it holds and, per entity and
component, the logged rows with their timelines. For tests and checks, not for speed.

Built on ``rerun.chunk.RrdReader`` (rerun-sdk 0.41): ``RrdReader(path).recordings()`` /
``.blueprints()`` list the stores, ``.store().stream().to_chunks()`` gives the chunks,
and ``Chunk.to_record_batch()`` an Arrow batch with one column per timeline (``step``,
``move`` as int64; ``arm_time`` as duration[ns]) and one per component
(``"Points2D:positions"``, ``"Scalars:scalars"``, ``"EncodedImage:blob"``, ...), one
row per ``log`` call. Rows of an entity are returned in logging order (by RowId).
"""

from __future__ import annotations

import subprocess
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import pyarrow as pa
import rerun.chunk as rrc

_CONTROL = "rerun.controls.RowId"
_SKIP_TIMELINES = ("log_time",)  # wall clock of the logging process: not ours


@dataclass
class Row:
    """One ``log`` call: its timelines (step, move: int; arm_time: s) and value."""

    times: dict
    value: object


@dataclass
class RrdContents:
    """What an .rrd holds (see :func:`read_rrd`)."""

    path: Path
    recordings: list
    blueprints: list
    # (entity, component) -> rows, each list in logging order
    temporal: dict = field(default_factory=dict)
    static: dict = field(default_factory=dict)

    def entities(self) -> set[str]:
        """Entity paths with any data, without the leading slash (as spelled in viz/paths.py)."""
        keys = list(self.temporal) + list(self.static)
        return {e.lstrip("/") for e, _ in keys if not e.startswith("/__")}

    def rows(self, entity: str, component: str) -> list[Row]:
        """Temporal rows of ``entity`` (as spelled in viz/paths.py) and ``component``."""
        return self.temporal.get(("/" + entity.lstrip("/"), component), [])

    def values(self, entity: str, component: str) -> list:
        return [r.value for r in self.rows(entity, component)]

    def static_value(self, entity: str, component: str):
        rows = self.static.get(("/" + entity.lstrip("/"), component), [])
        return rows[-1].value if rows else None


def _timeline_values(col: pa.Array) -> list:
    if pa.types.is_duration(col.type):
        return [None if v is None else v / 1e9 for v in col.cast(pa.int64()).to_pylist()]
    if pa.types.is_timestamp(col.type):
        return col.cast(pa.int64()).to_pylist()
    return col.to_pylist()


def _component_values(col: pa.Array) -> list:
    t = col.type
    # blobs (encoded images): list<list<uint8>> -> bytes per row, without Python int lists
    if pa.types.is_list(t) and pa.types.is_list(t.value_type) and \
            pa.types.is_uint8(t.value_type.value_type):
        out = []
        for i in range(len(col)):
            if not col[i].is_valid:
                out.append(None)
                continue
            inner = col[i].values
            out.append(b"".join(inner[j].values.to_numpy(zero_copy_only=False).tobytes()
                                for j in range(len(inner))))
        return out
    return col.to_pylist()


def read_rrd(path: str | Path) -> RrdContents:
    """Every row of the first recording store of ``path`` (blocks; loads it all)."""
    reader = rrc.RrdReader(Path(path))
    out = RrdContents(Path(path), reader.recordings(), reader.blueprints())
    temporal: dict = defaultdict(list)
    static: dict = defaultdict(list)
    try:
        chunks = reader.store().stream().to_chunks()
    except RuntimeError:  # no footer (a killed writer): read it front to back
        chunks = reader.stream().to_chunks()
    for chunk in chunks:
        rb = chunk.to_record_batch()
        names = rb.schema.names
        timelines = [n for n in chunk.timeline_names if n not in _SKIP_TIMELINES and n in names]
        times = {n: _timeline_values(rb.column(n)) for n in timelines}
        row_ids = rb.column(_CONTROL).to_pylist()
        target = static if chunk.is_static else temporal
        for name in names:
            if name == _CONTROL or name in chunk.timeline_names:
                continue
            vals = _component_values(rb.column(name))
            for i, v in enumerate(vals):
                if v is None:
                    continue
                target[(chunk.entity_path, name)].append(
                    (row_ids[i], Row({n: times[n][i] for n in timelines}, v)))
    for src, dst in ((temporal, out.temporal), (static, out.static)):
        for key, rows in src.items():
            rows.sort(key=lambda r: r[0])  # RowIds (TUIDs) sort in logging order
            dst[key] = [r for _, r in rows]
    return out


def verify_rrd(path: str | Path) -> subprocess.CompletedProcess:
    """Run ``rerun rrd verify PATH`` (blocks); returns the finished process."""
    from softarm_cli.viz.view import rerun_executable

    exe = rerun_executable()
    if exe is None:
        raise FileNotFoundError("the `rerun` executable (rerun-sdk) is not installed")
    return subprocess.run([exe, "rrd", "verify", str(path)], capture_output=True, text=True,
                          timeout=120)
