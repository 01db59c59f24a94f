"""Raw signals: every stream's channels as time series, CySkin also as a hex heatmap image.

Entities (``<stream>`` is the trial's stream key, e.g. ``cyskin/0``, ``biotac/F0``,
``robot/displacement``):

- ``raw/cyskin/<module>/taxels``: Scalars, one series per taxel, at the frame rate (50 Hz): the
  exact values.
- ``raw/cyskin/<module>/heatmap``: DepthImage (float16, colormapped, 18 x 20 px) of the 7 taxels
  on their hexagonal layout (``.../heatmap/numbers`` labels each cell with its taxel in the
  taxel's series colour). ``heatmap="trial"`` (the default) logs one image per trial, its frame
  of largest response (summed absolute change from the trial's first frame); ``"every"`` one
  per frame (about 720 bytes a frame, 25 times the taxels' own bytes); ``"off"`` none.
  Half floats are exact to 2048 and within 0.05 % above (the series hold the exact values).
- ``raw/biotac/<finger>/electrodes`` (19 series), ``pdc``, ``tac``, ``tdc``: at the frame rate
  (100 Hz); ``pac``: every PAC sample, exact. Recordings of files (:func:`log_trials`: ``info``,
  ``import``, ``acquire`` ``--rrd``, recipes) hold one BarChart per trial (``pac="trial"``):
  the trial's samples in time order (sample ``k`` at ``k / 2200`` s from its first frame, the
  22 of a frame before the next frame's), shown as the vibration signal of the trial at the
  time cursor. One Rerun row per sample (``pac="samples"``, the live view's layout: each sample
  on its own timestamp ``t + j * period / 22``, 2.2 kHz, drawn in the time series) costs about
  16.4 bytes a sample after rerun's LZ4 (its row id, a timeline, an offset and a float64) and
  made PHAC's recording 9x its MCAP; the bar chart costs 1.4 bytes a sample (uint16).
- ``raw/<stream>/<field>`` for any other stream (displacement, effort).
- ``raw/trials``: TextLog, one line per trial (object, pair, session, labels).

Timelines: ``trial`` (index), ``sample_time``: the trial's own clock, each trial shifted to
start on a whole second after the previous one ended (:func:`trial_slot_ns`), so a plot on
``sample_time`` shows trials one after another instead of on top of each other (the raw view
shows a window of about two trials around the time cursor); and ``time`` (the recorded
timestamps), on which recordings of files place each trial's line (its start) but not every
frame (``host_time=False``: 6 bytes a row, a quarter of PHAC's recording), and the live view
every frame (its decisions are on that clock).

Rows are batched across trials and sent with ``send_columns`` (``max_rows`` per call), so
logging a 2160-trial session costs a handful of calls, not one per frame.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import rerun as rr

from tacticli.records import Trial
from tacticli.viz import Sink
from tacticli.viz.blueprints import entity, raw_view

BIOTAC_CHANNELS = ("electrodes", "pdc", "tac", "tdc", "pac")
CYSKIN_PITCH_MM = 7.0  # Scimeca 2020 §III: 4 mm taxels on a 7 mm pitch
# Taxel centres (x, y) in pitch units: a hexagon read row by row (2, 3, 2), so taxel 3 is the
# centre. The recordings do not say which index sits where; this is the assumed order.
CYSKIN_HEX_LAYOUT = np.array(
    [
        [-0.5, -np.sqrt(3) / 2],
        [0.5, -np.sqrt(3) / 2],
        [-1.0, 0.0],
        [0.0, 0.0],
        [1.0, 0.0],
        [-0.5, np.sqrt(3) / 2],
        [0.5, np.sqrt(3) / 2],
    ]
)
HEATMAP_PX_PER_PITCH = 6  # 18 x 20 px: each hexagon about 6 px across
HEATMAP_MODES = ("trial", "every", "off")
PAC_LAYOUTS = ("trial", "samples")
GAP_NS = 500_000_000  # at least this much empty sample_time between two trials
SECOND_NS = 1_000_000_000


def taxel_color(j: int) -> list[int]:
    """Taxel ``j``'s series colour (the heatmap labels its cell in the same colour)."""
    from tacticli.viz.beliefs import PALETTE

    return PALETTE[j % len(PALETTE)].tolist()


def hex_index_map(
    layout: np.ndarray = CYSKIN_HEX_LAYOUT, px_per_pitch: int = HEATMAP_PX_PER_PITCH
) -> np.ndarray:
    """(H, W) int: the taxel each pixel shows (-1 outside every cell).

    A cell is the taxel's hexagon of the lattice (inradius half a pitch, flat sides facing its
    neighbours at 0, 60 and 120 degrees), i.e. its Voronoi cell cropped to the sensor.
    """
    lo = layout.min(axis=0) - 0.6
    hi = layout.max(axis=0) + 0.6
    w, h = np.ceil((hi - lo) * px_per_pitch).astype(int)
    xs = lo[0] + (np.arange(w) + 0.5) / px_per_pitch
    ys = lo[1] + (np.arange(h) + 0.5) / px_per_pitch
    P = np.stack(np.meshgrid(xs, ys), axis=-1)  # (H, W, 2)
    ang = np.deg2rad([0.0, 60.0, 120.0])
    U = np.stack([np.cos(ang), np.sin(ang)], axis=1)  # (3, 2) neighbour directions
    d = P[:, :, None, :] - layout[None, None]  # (H, W, n, 2)
    hexnorm = np.abs(d @ U.T).max(axis=-1)  # (H, W, n)
    idx = hexnorm.argmin(axis=-1)
    inside = np.take_along_axis(hexnorm, idx[..., None], axis=-1)[..., 0] <= 0.5
    return np.where(inside, idx, -1)


def heatmap_images(values: np.ndarray, index_map: np.ndarray) -> np.ndarray:
    """(N, H, W) float16 images of (N, n_taxels) frames; 0 (a depth image's "no value", drawn
    transparent) outside the taxels."""
    v = np.asarray(values, dtype=np.float16)
    img = v[:, np.maximum(index_map, 0)]
    img[:, index_map < 0] = 0.0
    return img


def trial_slot_ns(span_ns: int) -> int:
    """sample_time a trial of ``span_ns`` occupies: its span plus a gap, rounded up to a whole
    second (so every trial starts on a whole second of ``sample_time``)."""
    return int(-(-(max(int(span_ns), 0) + GAP_NS) // SECOND_NS) * SECOND_NS)


def peak_frame(values: np.ndarray) -> int:
    """Index of the frame that differs most from the first (sum of absolute taxel changes)."""
    v = np.asarray(values, dtype=np.float64)
    return int(np.argmax(np.abs(v - v[:1]).sum(axis=1))) if len(v) else 0


@dataclass
class _Batch:
    """Rows of one entity waiting to be sent: values plus their three time columns."""

    values: list[Any] = field(default_factory=list)
    trial: list[int] = field(default_factory=list)
    lengths: list[int] = field(default_factory=list)
    sample_ns: list[np.ndarray] = field(default_factory=list)
    time_ns: list[np.ndarray] = field(default_factory=list)
    rows: int = 0

    def add(self, values: Any, trial: int, sample_ns: np.ndarray, time_ns: np.ndarray) -> None:
        self.values.append(values)
        self.trial.append(trial)
        self.lengths.append(len(sample_ns))
        self.sample_ns.append(sample_ns)
        self.time_ns.append(time_ns)
        self.rows += len(sample_ns)

    def indexes(self, host_time: bool = True) -> list[rr.TimeColumn]:
        trial = np.repeat(np.asarray(self.trial, np.int64), self.lengths)
        cols = [
            rr.TimeColumn("trial", sequence=trial),
            rr.TimeColumn(
                "sample_time", duration=np.concatenate(self.sample_ns).view("timedelta64[ns]")
            ),
        ]
        if host_time:
            ts = np.concatenate(self.time_ns).view("datetime64[ns]")
            cols.append(rr.TimeColumn("time", timestamp=ts))
        return cols


@dataclass
class RawSummary:
    """What was logged: trials, and rows per entity path."""

    trials: int = 0
    rows: dict[str, int] = field(default_factory=dict)
    streams: dict[str, list[str]] = field(default_factory=dict)


class RawLogger:
    """Accumulates trials and sends them in batches; use :func:`log_trials` unless streaming."""

    def __init__(
        self,
        sink: Sink,
        *,
        heatmap: str | bool = "trial",
        max_rows: int = 250_000,
        pac: str = "samples",
        host_time: bool = True,
    ):
        self.sink = sink
        if pac not in PAC_LAYOUTS:
            raise ValueError(f"pac: expected one of {PAC_LAYOUTS}, got {pac!r}")
        self.pac = pac
        self.host_time = host_time
        if heatmap is True or heatmap is False:
            heatmap = "every" if heatmap else "off"
        if heatmap not in HEATMAP_MODES:
            raise ValueError(f"heatmap: expected one of {HEATMAP_MODES}, got {heatmap!r}")
        self.heatmap = heatmap
        self.offset_ns = 0  # sample_time of the next trial's start
        self.slot_ns = SECOND_NS  # the longest trial's slot: the raw view's window
        self.max_rows = max_rows
        self.batches: dict[str, _Batch] = defaultdict(_Batch)
        self.kinds: dict[str, str] = {}
        self.summary = RawSummary()
        self.texts: list[str] = []
        self.text_times: list[int] = []
        self._pending = 0
        self._hex = hex_index_map()
        self._range: dict[str, tuple[float, float]] = {}
        self._paths: dict[tuple[str, str], str] = {}

    # ------------------------------------------------------------------ per trial
    def add(self, trial: Trial) -> None:
        i = self.begin(trial)
        span = 0
        for name, s in trial.streams.items():
            if len(s) and s.fields:
                span = max(span, self.add_stream(i, name, s.fields, s.t_ns, trial.start_ns))
        self.end(span)

    def begin(self, trial: Trial) -> int:
        """Start trial ``trial`` (its header is enough): its index on the ``trial`` timeline."""
        i = self.summary.trials
        self.summary.trials += 1
        self.texts.append(_describe(trial))
        self.text_times.append((int(trial.start_ns), self.offset_ns))
        return i

    def add_stream(
        self,
        i: int,
        name: str,
        fields: Mapping[str, Any],
        t_ns: np.ndarray,
        start_ns: int,
        *,
        heatmap: bool = True,
        time_ns: np.ndarray | None = None,
    ) -> int:
        """Frames of stream ``name`` of trial ``i`` (the whole trial's, or the next chunk of
        them: a live session sends them as they come, ``heatmap`` False until the trial's
        peak frame is known); returns their span from ``start_ns`` plus one frame period.

        ``t_ns`` places them on ``sample_time``; ``time_ns`` (default ``t_ns``) on ``time``: a
        live session gives the device clock for the first (evenly spaced frames) and the host
        receive time for the second (the clock its decisions are on).
        """
        t = np.asarray(t_ns, np.int64)
        tt = t if time_ns is None else np.asarray(time_ns, np.int64)
        rel = t - np.int64(start_ns)
        span = int(rel.max()) + (int(np.median(np.diff(t))) if len(t) > 1 else 0)
        rel = rel + np.int64(self.offset_ns)
        sensor = name.split("/")[0]
        for ch, arr in fields.items():
            a = np.asarray(arr)
            if sensor == "biotac" and ch == "pac":
                self._pac(name, a, i, rel, tt, t)
                continue
            self._put(name, ch, a.reshape(len(a), -1), i, rel, tt, "scalars")
            if heatmap and sensor == "cyskin" and ch == "taxels":
                self.add_heatmap(i, name, a, t, start_ns, time_ns=tt)
        return span

    def add_heatmap(
        self,
        i: int,
        name: str,
        taxels: np.ndarray,
        t_ns: np.ndarray,
        start_ns: int,
        *,
        time_ns: np.ndarray | None = None,
    ) -> None:
        """The CySkin heatmap of trial ``i``'s taxels (per ``heatmap``: its peak frame, every
        frame, or none); times as :meth:`add_stream`'s."""
        a = np.asarray(taxels)
        if self.heatmap == "off" or a.ndim != 2 or a.shape[1] != len(CYSKIN_HEX_LAYOUT):
            return
        t = np.asarray(t_ns, np.int64)
        tt = t if time_ns is None else np.asarray(time_ns, np.int64)
        rel = t - np.int64(start_ns) + np.int64(self.offset_ns)
        if self.heatmap == "trial":
            k = peak_frame(a)
            a, rel, tt = a[k : k + 1], rel[k : k + 1], tt[k : k + 1]
        self._put(name, "heatmap", a, i, rel, tt, "heatmap")

    def end(self, span_ns: int) -> None:
        """The current trial spans ``span_ns``: the next one starts after it on sample_time."""
        slot = trial_slot_ns(span_ns)
        self.slot_ns = max(self.slot_ns, slot)
        self.offset_ns += slot
        if self._pending >= self.max_rows:
            self.flush()

    def _pac(
        self,
        stream: str,
        pac: np.ndarray,
        i: int,
        rel: np.ndarray,
        t: np.ndarray,
        clock: np.ndarray | None = None,
    ) -> None:
        if self.pac == "trial":  # the whole trial's samples in one bar chart, in time order
            self._put(stream, "pac", pac.reshape(1, -1), i, rel[:1], t[:1], "bars")
            return
        k = pac.shape[1] if pac.ndim == 2 else 1
        c = t if clock is None else clock  # the frames' own clock gives the period
        period = int(np.median(np.diff(c))) if len(c) > 1 else 10_000_000
        offs = np.arange(k, dtype=np.int64) * period // k  # sample j of a frame, evenly spaced
        tt = (t[:, None] + offs[None]).reshape(-1)
        rr_ = (rel[:, None] + offs[None]).reshape(-1)
        self._put(stream, "pac", pac.reshape(-1, 1), i, rr_, tt, "scalars")

    def _put(
        self,
        stream: str,
        ch: str,
        values: np.ndarray,
        i: int,
        rel: np.ndarray,
        t: np.ndarray,
        kind: str,
    ) -> None:
        path = self._paths.get((stream, ch))
        if path is None:
            path = self._paths[(stream, ch)] = entity("raw", *stream.split("/"), ch)
            self.kinds[path] = kind
            self.summary.streams.setdefault(stream, []).append(ch)
            self._static(path, stream, ch, values, kind)
        self.batches[path].add(values, i, rel, t)
        self._pending += values.size if kind == "bars" else len(t)

    def _static(self, path: str, stream: str, ch: str, values: np.ndarray, kind: str) -> None:
        rec = self.sink.rec
        if kind == "bars":
            return
        if kind == "heatmap":
            h, w = self._hex.shape
            fmt = rr.components.ImageFormat(
                width=w, height=h, channel_datatype="F16", color_model="L"
            )
            rec.log(
                path,
                rr.DepthImage.from_fields(
                    format=fmt, meter=1.0, colormap="Viridis", magnification_filter="Nearest"
                ),
                static=True,
            )
            centres = (
                CYSKIN_HEX_LAYOUT - (CYSKIN_HEX_LAYOUT.min(axis=0) - 0.6)
            ) * HEATMAP_PX_PER_PITCH
            rec.log(
                f"{path}/numbers",
                rr.Points2D(
                    centres,
                    radii=rr.Radius.ui_points(0.0),
                    labels=[f"taxel {j}" for j in range(len(centres))],
                    colors=[taxel_color(j) for j in range(len(centres))],
                    show_labels=True,
                ),
                static=True,
            )
            return
        width = values.shape[1]
        if width == 1:
            names = [ch]
        elif ch == "taxels":
            names = [f"taxel {j}" for j in range(width)]
        elif ch == "electrodes":
            names = [f"E{j + 1}" for j in range(width)]
        else:
            names = [f"{ch}[{j}]" for j in range(width)]
        colors = [taxel_color(j) for j in range(width)] if ch == "taxels" else None
        rec.log(path, rr.SeriesLines(names=names, widths=[1.0] * width, colors=colors), static=True)

    # ------------------------------------------------------------------ sending
    def flush(self) -> None:
        rec = self.sink.rec
        for path, b in self.batches.items():
            if not b.rows:
                continue
            if self.kinds[path] == "bars":  # one row per trial, each of its own length
                tensors = rr.components.TensorDataBatch(_tensors([v.reshape(-1) for v in b.values]))
                cols = [rr.ComponentColumn(rr.BarChart.descriptor_values(), tensors)]
                rec.send_columns(path, indexes=b.indexes(self.host_time), columns=cols)
                self.summary.rows[path] = self.summary.rows.get(path, 0) + b.rows
                continue
            vals = np.concatenate(b.values)  # one conversion per batch, not per trial
            if self.kinds[path] == "heatmap":
                lo, hi = self._range.get(path, (np.inf, -np.inf))
                self._range[path] = (min(lo, float(vals.min())), max(hi, float(vals.max())))
                imgs = heatmap_images(vals, self._hex)
                cols = rr.DepthImage.columns(
                    buffer=np.ascontiguousarray(imgs).reshape(len(imgs), -1).view(np.uint8)
                )
            elif vals.shape[1] == 1:  # one scalar per row (PAC samples): rerun's own rows
                cols = rr.Scalars.columns(scalars=vals.reshape(-1).astype(np.float64))
            else:
                cols = rr.Scalars.columns(scalars=vals.reshape(-1).astype(np.float64)).partition(
                    np.full(len(vals), vals.shape[1])
                )
            rec.send_columns(path, indexes=b.indexes(self.host_time), columns=cols)
            self.summary.rows[path] = self.summary.rows.get(path, 0) + b.rows
        self.batches.clear()
        self._pending = 0
        if self.texts:
            path = entity("raw", "trials")
            n = len(self.texts)
            start, offset = np.asarray(self.text_times, np.int64).reshape(-1, 2).T
            first = self.summary.trials - n
            rec.send_columns(
                path,
                indexes=[
                    rr.TimeColumn("trial", sequence=np.arange(first, first + n)),
                    rr.TimeColumn("sample_time", duration=offset.view("timedelta64[ns]")),
                    rr.TimeColumn("time", timestamp=start.view("datetime64[ns]")),
                ],
                columns=rr.TextLog.columns(text=self.texts, level=["INFO"] * n),
            )
            self.summary.rows[path] = self.summary.rows.get(path, 0) + n
            self.texts, self.text_times = [], []

    def finish(self) -> RawSummary:
        self.flush()
        for path, (lo, hi) in self._range.items():  # one colour scale for the whole dataset
            self.sink.rec.log(path, rr.DepthImage.from_fields(depth_range=[lo, hi]), static=True)
        bars = {p for p, k in self.kinds.items() if k == "bars"}
        self.sink.add_view(
            "raw",
            raw_view(self.summary.streams, window_s=self.slot_ns / SECOND_NS, bar_charts=bars),
            timeline="sample_time",
        )
        return self.summary


_TENSOR_DTYPES = {
    np.dtype(t): code
    for t, code in (
        (np.uint8, "U8"), (np.uint16, "U16"), (np.uint32, "U32"), (np.uint64, "U64"),
        (np.int8, "I8"), (np.int16, "I16"), (np.int32, "I32"), (np.int64, "I64"),
        (np.float16, "F16"), (np.float32, "F32"), (np.float64, "F64"),
    )
}  # fmt: skip


def _tensors(values: list[np.ndarray]) -> Any:
    """Rerun's TensorData array of 1-D tensors (one per element of ``values``, one dtype),
    built from buffers: rerun's own conversion calls ``pa.array([0, n])`` and ``to_numpy``,
    which import pandas (0.4 s). The same array as ``TensorDataBatch(TensorData(array=v))``."""
    import pyarrow as pa

    def buf(a: Any, dtype: Any) -> Any:
        return pa.py_buffer(np.ascontiguousarray(a, dtype=dtype))

    dt = rr.components.TensorDataBatch._ARROW_DATATYPE
    union, shape_t, names_t = (dt.field(k).type for k in ("buffer", "shape", "names"))
    n = len(values)
    lengths = np.array([len(v) for v in values], np.int64)
    offsets = np.concatenate([[0], np.cumsum(lengths)])
    data = np.concatenate(values) if n else np.empty(0, np.uint16)
    code = [f.name for f in union].index(_TENSOR_DTYPES[data.dtype])
    item = union[code].type
    flat = pa.Array.from_buffers(item.value_type, len(data), [None, buf(data, data.dtype)])
    child = pa.Array.from_buffers(item, n, [None, buf(offsets, np.int32)], children=[flat])
    children = [child if i == code else pa.nulls(0, f.type) for i, f in enumerate(union)]
    kinds, where = buf(np.full(n, code), np.int8), buf(np.arange(n), np.int32)
    buffers = pa.Array.from_buffers(union, n, [None, kinds, where], children=children)
    dims = pa.Array.from_buffers(shape_t.value_type, n, [None, buf(lengths, np.uint64)])
    shape = pa.Array.from_buffers(
        shape_t, n, [None, buf(np.arange(n + 1), np.int32)], children=[dims]
    )
    no_text = pa.Array.from_buffers(
        names_t.value_type, 0, [None, buf([0], np.int32), buf([], np.uint8)]
    )
    names = pa.Array.from_buffers(
        names_t, n, [buf(np.zeros(-(-n // 8)), np.uint8), buf(np.zeros(n + 1), np.int32)],
        null_count=n, children=[no_text],
    )  # fmt: skip
    return pa.StructArray.from_arrays([shape, names, buffers], fields=list(dt))


def _describe(t: Trial) -> str:
    labels = ", ".join(f"{k}={v}" for k, v in t.labels.items() if k != "object")
    return f"{t.trial_id}: {t.object} {t.pair} session {t.session}" + (
        f" ({labels})" if labels else ""
    )


def log_trials(
    sink: Sink,
    trials: Iterable[Trial],
    *,
    heatmap: str | bool = "trial",
    max_rows: int = 250_000,
    pac: str = "trial",
    host_time: bool = False,
) -> RawSummary:
    """Log the raw streams of ``trials`` (numbered 0, 1, ... on the ``trial`` timeline);
    ``heatmap``: ``"trial"`` (one image per trial), ``"every"`` (per frame) or ``"off"``;
    ``pac``: ``"trial"`` (one bar chart per trial) or ``"samples"`` (one row per sample);
    ``host_time``: the signals on the ``time`` timeline too (the trial lines always are)."""
    logger = RawLogger(sink, heatmap=heatmap, max_rows=max_rows, pac=pac, host_time=host_time)
    for t in trials:
        logger.add(t)
    return logger.finish()
