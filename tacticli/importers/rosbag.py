"""ROS 1 ``.bag`` files and ROS 2 bags (sqlite3 or mcap storage) -> tacticli sessions.

Read with the ``rosbags`` library (pure Python, no ROS install). Messages understood:

=================================  =============================================================
message type                       becomes
=================================  =============================================================
``biotac_sensors/BioTacHand``      one ``biotac/F<bt_position>`` stream per BioTac in ``bt_data``
                                   (electrodes, pdc, tac, tdc, and the message's PAC samples)
``sr_robot_msgs/BiotacAll``        ``biotac/F0..F4`` (ff, mf, rf, lf, th); 19 or 24 (BioTac SP)
                                   electrodes, the two PAC samples ``pac0, pac1`` of each message
``sensor_msgs/JointState``         ``robot/displacement`` (``disp_rad`` = position, ``effort``)
anything with ``--map``            ``TOPIC=STREAM[:ATTR[:UNIT]]``: the numeric sequence at
                                   ``ATTR`` (dotted, default ``data``) as ``cyskin/<m>`` taxels
                                   or ``robot/<name>`` displacement in ``UNIT`` (default mm)
=================================  =============================================================

A bag's own message definitions are used as they are; the shipped ones (``tacticli/ros/msg``)
decode bags that lack them. Times: ``log_time`` is the bag's receive time (wall clock, kept as
it is), the device time is ``header.stamp`` where the message has a non-zero one.

Trials: one per bag (``--object`` names it); or from a label topic (``--labels-from``:
``std_msgs/String`` messages holding a JSON object, or ``key=value,...``, each starting a trial
with those labels — ``object``, ``movement``, ``morphology``, ``session``, ``trial`` fill the
trial's own fields — and ``{}``/``end`` ending it); or split at pauses in contact
(``--trial-gap SECONDS``: contact = any BioTac's PDC above its baseline, the median of its first
10 frames, by ``contact_threshold`` counts; each trial runs from the middle of the pause before
it to the middle of the pause after it). Frames outside every trial are counted and dropped.

A BioTac whose channels never change, or whose values lie outside the 12-bit ADC range
(0..4095) in most frames, is unplugged: it is reported and left out, never averaged into
features.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tacticli.errors import FormatError, InputError
from tacticli.importers import (
    ImportSummary,
    Progress,
    Timer,
    source_str,
    with_progress,
    write_counted,
)
from tacticli.records import NO_MORPHOLOGY, Morphology, Movement, Stream, Trial
from tacticli.store import topic_for

BIOTAC_HAND = "biotac_sensors/msg/BioTacHand"
BIOTAC_ALL = "sr_robot_msgs/msg/BiotacAll"
JOINT_STATE = "sensor_msgs/msg/JointState"
STRING = "std_msgs/msg/String"
SHADOW_FINGERS = ("ff", "mf", "rf", "lf", "th")
ADC_MAX = 4095
SPECIAL = ("object", "movement", "morphology", "session", "trial")
BASELINE_FRAMES = 10


@dataclass(frozen=True)
class TopicMap:
    """``--map TOPIC=STREAM[:ATTR[:UNIT]]``: a generic numeric field as a tacticli stream."""

    topic: str
    stream: str
    attr: str = "data"
    unit: str = "mm"

    @classmethod
    def parse(cls, spec: str) -> TopicMap:
        topic, eq, rest = spec.partition("=")
        parts = rest.split(":")
        if not eq or not topic.startswith("/") or not parts[0]:
            raise InputError(
                f"expected TOPIC=STREAM[:ATTR[:UNIT]], e.g. /skin=cyskin/0:data, got {spec!r}",
                field="--map",
            )
        stream = parts[0]
        kind = stream.split("/", 1)[0]
        if kind not in ("cyskin", "robot") or "/" not in stream:
            raise InputError(
                f"--map streams are cyskin/<module> or robot/<name>, got {stream!r}", field="--map"
            )
        topic_for(stream)
        attr = parts[1] if len(parts) > 1 and parts[1] else "data"
        unit = parts[2] if len(parts) > 2 and parts[2] else "mm"
        if len(parts) > 3 or not unit.isalpha():
            raise InputError(f"expected TOPIC=STREAM[:ATTR[:UNIT]], got {spec!r}", field="--map")
        return cls(topic, stream, attr, unit)


@dataclass
class _Frames:
    """Frames of one stream, appended message by message."""

    t_ns: list[int] = field(default_factory=list)
    dev_ns: list[int] = field(default_factory=list)
    rows: dict[str, list[Any]] = field(default_factory=dict)

    def add(self, t_ns: int, dev_ns: int, **values: Any) -> None:
        self.t_ns.append(t_ns)
        self.dev_ns.append(dev_ns)
        for k, v in values.items():
            self.rows.setdefault(k, []).append(v)

    def stream(self, path: Path, name: str) -> Stream:
        fields: dict[str, np.ndarray] = {}
        for k, v in self.rows.items():
            widths = {np.size(x) for x in v}
            if len(widths) > 1:
                raise FormatError(
                    f"field {k} changes length between messages ({sorted(widths)})",
                    path=path,
                    field=name,
                )
            fields[k] = np.asarray(v)
        order = np.argsort(np.asarray(self.t_ns, np.int64), kind="stable")
        return Stream(
            t_ns=np.asarray(self.t_ns, np.int64)[order],
            device_t_ns=np.asarray(self.dev_ns, np.int64)[order],
            fields={k: v[order] for k, v in fields.items()},
        )


@dataclass
class BagReport:
    """What an import saw beyond the trials: unplugged fingers, dropped frames, topics used."""

    topics: dict[str, str] = field(default_factory=dict)
    unplugged: dict[str, str] = field(default_factory=dict)
    dropped_frames: int = 0

    def warnings(self) -> list[str]:
        out = [f"{s}: left out, {why}" for s, why in sorted(self.unplugged.items())]
        if self.dropped_frames:
            out.append(f"{self.dropped_frames} frames outside every trial were dropped")
        return out


def _stamp_ns(msg: Any) -> int:
    header = getattr(msg, "header", None)
    stamp = getattr(header, "stamp", None)
    if stamp is None:
        return 0
    return int(stamp.sec) * 1_000_000_000 + int(getattr(stamp, "nanosec", 0))


def _attr(msg: Any, path: str, where: str) -> np.ndarray:
    obj = msg
    for part in path.split("."):
        if not hasattr(obj, part):
            raise InputError(f"message has no field {path!r}", field=where)
        obj = getattr(obj, part)
    arr = np.atleast_1d(np.asarray(obj))
    if arr.dtype.kind not in "iuf" or arr.ndim != 1:
        raise InputError(f"field {path!r} is not a numeric sequence", field=where)
    return arr


def _flavour(path: Path) -> str:
    return "ros1" if path.is_file() and path.suffix == ".bag" else "ros2"


def _open(path: Path) -> Any:
    from rosbags.highlevel import AnyReader

    from tacticli.ros import typestore

    if not path.exists():
        raise InputError("no such file or folder", path=path)
    try:
        reader = AnyReader([path], default_typestore=typestore(_flavour(path)))  # type: ignore[arg-type]
        reader.open()
    except Exception as exc:  # rosbags raises its own error types per storage plugin
        raise FormatError(f"not a readable ROS bag ({exc})", path=path) from exc
    return reader


def read_bag_streams(
    path: str | os.PathLike[str],
    *,
    topics: Sequence[str] | None = None,
    maps: Sequence[TopicMap] = (),
    labels_from: str | None = None,
    report: BagReport | None = None,
) -> tuple[dict[str, Stream], list[tuple[int, dict[str, str] | None]]]:
    """Every tacticli stream of one bag, and the label events (``(t_ns, labels | None)``)."""
    path = Path(path)
    report = BagReport() if report is None else report
    mapped = {m.topic: m for m in maps}
    frames: dict[str, _Frames] = {}
    events: list[tuple[int, dict[str, str] | None]] = []
    reader = _open(path)
    try:
        conns = []
        for c in reader.connections:
            if labels_from is not None and c.topic == labels_from:
                if c.msgtype != STRING:
                    raise InputError(
                        f"label topic has type {c.msgtype}, expected std_msgs/String",
                        path=path,
                        field=labels_from,
                    )
                conns.append(c)
                continue
            if topics and c.topic not in topics and c.topic not in mapped:
                continue
            if c.topic in mapped or c.msgtype in (BIOTAC_HAND, BIOTAC_ALL, JOINT_STATE):
                report.topics[c.topic] = c.msgtype
                conns.append(c)
        missing = [t for t in (topics or ()) if t not in report.topics]
        if missing:
            raise InputError(
                f"no such topic of a known type; the bag has {_topic_list(reader)}",
                path=path,
                field=",".join(missing),
            )
        if labels_from is not None and not any(c.topic == labels_from for c in conns):
            raise InputError("no such topic in the bag", path=path, field=labels_from)
        if not report.topics:
            raise InputError(
                "no topic of a known type (BioTacHand, BiotacAll, JointState); name others "
                f"with --map; the bag has {_topic_list(reader)}",
                path=path,
            )
        for conn, t_ns, raw in reader.messages(connections=conns):
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception as exc:  # a damaged message: name it, do not guess
                raise FormatError(
                    f"message at t={t_ns} ns does not decode as {conn.msgtype} ({exc})",
                    path=path,
                    field=conn.topic,
                ) from exc
            dev = _stamp_ns(msg) or t_ns
            if conn.topic == labels_from:
                events.append((t_ns, _labels(msg.data, path, conn.topic)))
            elif conn.topic in mapped:
                m = mapped[conn.topic]
                values = _attr(msg, m.attr, conn.topic)
                f = frames.setdefault(m.stream, _Frames())
                if m.stream.startswith("cyskin/"):
                    f.add(t_ns, dev, taxels=_as_int(values, path, conn.topic))
                else:
                    f.add(t_ns, dev, **{f"disp_{m.unit}": values.astype(np.float64)})
            elif conn.msgtype == BIOTAC_HAND:
                for bt in msg.bt_data:
                    frames.setdefault(f"biotac/F{int(bt.bt_position)}", _Frames()).add(
                        t_ns,
                        dev,
                        electrodes=np.asarray(bt.electrode_data, np.int64),
                        pdc=int(bt.pdc_data),
                        tac=int(bt.tac_data),
                        tdc=int(bt.tdc_data),
                        pac=np.asarray(bt.pac_data, np.int64),
                    )
            elif conn.msgtype == BIOTAC_ALL:
                for i, bt in enumerate(msg.tactiles):
                    frames.setdefault(f"biotac/F{i}", _Frames()).add(
                        t_ns,
                        dev,
                        electrodes=np.asarray(bt.electrodes, np.int64),
                        pdc=int(bt.pdc),
                        tac=int(bt.tac),
                        tdc=int(bt.tdc),
                        pac=np.array([bt.pac0, bt.pac1], np.int64),
                    )
            else:  # JointState
                values = {"disp_rad": np.asarray(msg.position, np.float64)}
                if len(msg.effort):
                    values["effort"] = np.asarray(msg.effort, np.float64)
                frames.setdefault("robot/displacement", _Frames()).add(t_ns, dev, **values)
    finally:
        reader.close()
    streams: dict[str, Stream] = {}
    for name, f in sorted(frames.items()):
        s = f.stream(path, name)
        if name.startswith("biotac/"):
            why = unplugged(s)
            if why:
                report.unplugged[name] = why
                continue
            s = Stream(
                t_ns=s.t_ns,
                device_t_ns=s.device_t_ns,
                fields={k: v.astype(np.uint16) for k, v in s.fields.items()},
            )
        streams[name] = s
    if not streams:
        raise InputError("every BioTac in the bag is unplugged; nothing to import", path=path)
    return streams, events


def _topic_list(reader: Any) -> str:
    return ", ".join(f"{c.topic} ({c.msgtype})" for c in reader.connections) or "no topics"


def _as_int(values: np.ndarray, path: Path, topic: str) -> np.ndarray:
    if values.dtype.kind == "f" and (
        not np.all(np.isfinite(values)) or np.any(values != np.round(values))
    ):
        raise FormatError("taxel values must be integers (raw counts)", path=path, field=topic)
    if np.any(np.abs(values) > np.iinfo(np.int32).max):
        raise FormatError("taxel values outside the int32 range", path=path, field=topic)
    return values.astype(np.int64)


def unplugged(s: Stream) -> str:
    """Why a BioTac stream is an unplugged finger (``""`` if it is plugged in)."""
    cols = [np.asarray(v).reshape(len(s), -1) for v in s.fields.values()]
    if not cols or len(s) == 0:
        return "no frames"
    allv = np.concatenate(cols, axis=1)
    out_of_range = np.any((allv < 0) | (allv > ADC_MAX), axis=1)
    if out_of_range.mean() > 0.5:
        return f"values outside 0..{ADC_MAX} in {out_of_range.mean():.0%} of frames (unplugged)"
    if len(s) > 1 and np.all(np.ptp(allv, axis=0) == 0):
        return "every channel is constant (unplugged)"
    return ""


def _labels(text: str, path: Path, topic: str) -> dict[str, str] | None:
    s = text.strip()
    if s in ("", "end", "{}"):
        return None
    if s.startswith("{"):
        try:
            doc = json.loads(s)
        except json.JSONDecodeError as exc:
            raise FormatError(
                f"label message is not JSON ({exc.msg})", path=path, field=topic
            ) from exc
        if not isinstance(doc, dict):
            raise FormatError("label message must be a JSON object", path=path, field=topic)
        if doc.get("end"):
            return None
        return {str(k): str(v) for k, v in doc.items()}
    out: dict[str, str] = {}
    for part in s.split(","):
        k, eq, v = part.partition("=")
        if not eq or not k.strip():
            raise FormatError(
                f"label message must be JSON or key=value,..., got {s!r}", path=path, field=topic
            )
        out[k.strip()] = v.strip()
    return out


def _contact(streams: Mapping[str, Stream], threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """Times (sorted, every BioTac frame) and whether any BioTac is in contact then."""
    ts, cs = [], []
    for name, s in streams.items():
        if not name.startswith("biotac/") or "pdc" not in s.fields:
            continue
        pdc = s.fields["pdc"].astype(np.float64)
        base = np.median(pdc[:BASELINE_FRAMES])
        ts.append(s.t_ns)
        cs.append(pdc - base > threshold)
    if not ts:
        raise InputError("--trial-gap needs a BioTac stream (it detects contact from PDC)")
    t = np.concatenate(ts)
    c = np.concatenate(cs)
    order = np.argsort(t, kind="stable")
    return t[order], c[order]


def _gap_spans(streams: Mapping[str, Stream], gap_s: float, threshold: float) -> list[tuple]:
    t, c = _contact(streams, threshold)
    tc = t[c]
    if not len(tc):
        return []
    gap_ns = int(gap_s * 1e9)
    breaks = np.flatnonzero(np.diff(tc) >= gap_ns)
    starts = np.r_[tc[0], tc[breaks + 1]]
    ends = np.r_[tc[breaks], tc[-1]]
    cuts = (ends[:-1] + starts[1:]) // 2
    lo = np.r_[t[0], cuts]
    hi = np.r_[cuts, t[-1] + 1]
    return [(int(a), int(b), None) for a, b in zip(lo, hi, strict=True)]


def _label_spans(
    events: list[tuple[int, dict[str, str] | None]], end_ns: int
) -> list[tuple[int, int, dict[str, str] | None]]:
    spans = []
    events = sorted(events, key=lambda e: e[0])
    for i, (t, labels) in enumerate(events):
        if labels is None:
            continue
        nxt = events[i + 1][0] if i + 1 < len(events) else end_ns + 1
        spans.append((t, nxt, labels))
    return spans


def _cut(s: Stream, lo: int, hi: int) -> Stream:
    keep = (s.t_ns >= lo) & (s.t_ns < hi)
    return Stream(
        t_ns=s.t_ns[keep],
        device_t_ns=None if s.device_t_ns is None else s.device_t_ns[keep],
        fields={k: v[keep] for k, v in s.fields.items()},
    )


TACTICLI_TYPES = {
    "tacticli_msgs/msg/BioTacFrame",
    "tacticli_msgs/msg/CySkinFrame",
    "tacticli_msgs/msg/Displacement",
}
TRIAL_EVENT = "tacticli_msgs/msg/TrialEvent"


def _is_tacticli_bag(path: Path) -> bool:
    reader = _open(path)
    try:
        return any(c.msgtype == TRIAL_EVENT for c in reader.connections)
    finally:
        reader.close()


def read_tacticli_bag(path: str | os.PathLike[str]) -> Iterator[Trial]:
    """The trials of a bag that ``tacticli export ros2`` wrote, exactly as they were: headers
    from the trial events, every frame to the trial its ``trial_id`` names."""
    path = Path(path)
    reader = _open(path)
    headers: dict[str, dict[str, Any]] = {}
    order: list[str] = []
    frames: dict[tuple[str, str], _Frames] = {}
    try:
        conns = [c for c in reader.connections if c.msgtype in TACTICLI_TYPES | {TRIAL_EVENT}]
        for conn, t_ns, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.msgtype == TRIAL_EVENT:
                if msg.event == "start":
                    doc = json.loads(msg.header_json)
                    doc.pop("event", None)
                    headers[msg.trial_id] = doc
                    order.append(msg.trial_id)
                continue
            stream = msg.header.frame_id
            dev = int(msg.device_time_us) * 1000
            f = frames.setdefault((msg.trial_id, stream), _Frames())
            if conn.msgtype.endswith("BioTacFrame"):
                f.add(
                    t_ns,
                    dev,
                    electrodes=np.asarray(msg.electrodes),
                    pdc=int(msg.pdc),
                    tac=int(msg.tac),
                    tdc=int(msg.tdc),
                    pac=np.asarray(msg.pac),
                )
            elif conn.msgtype.endswith("CySkinFrame"):
                f.add(t_ns, dev, taxels=np.asarray(msg.taxels))
            else:
                values = {f"disp_{msg.unit}": np.asarray(msg.values, np.float64)}
                if len(msg.effort):
                    values["effort"] = np.asarray(msg.effort, np.float64)
                f.add(t_ns, dev, **values)
    except (json.JSONDecodeError, AttributeError) as exc:
        raise FormatError(f"damaged tacticli trial event ({exc})", path=path) from exc
    finally:
        reader.close()
    dtypes = {"cyskin": np.int32, "biotac": np.uint16}
    for tid in order:
        streams = {}
        for (t, stream), f in frames.items():
            if t != tid:
                continue
            s = f.stream(path, stream)
            dt = dtypes.get(stream.split("/", 1)[0])
            fields = {k: (v.astype(dt) if dt is not None else v) for k, v in s.fields.items()}
            streams[stream] = Stream(t_ns=s.t_ns, device_t_ns=s.device_t_ns, fields=fields)
        yield Trial.from_header(headers[tid], streams)


def read_rosbag(
    path: str | os.PathLike[str],
    *,
    topics: Sequence[str] | None = None,
    maps: Sequence[TopicMap] = (),
    object: str | None = None,
    movement: str | None = None,
    morphology: str | None = None,
    session: str | None = None,
    labels_from: str | None = None,
    trial_gap_s: float | None = None,
    contact_threshold: float = 10.0,
    report: BagReport | None = None,
) -> Iterator[Trial]:
    """The trials of one bag (see the module docstring for how trials are found)."""
    path = Path(path)
    if labels_from is None and trial_gap_s is None and _is_tacticli_bag(path):
        yield from read_tacticli_bag(path)
        return
    if labels_from is not None and trial_gap_s is not None:
        raise InputError("give --labels-from or --trial-gap, not both")
    if labels_from is None and object is None:
        raise InputError("name the object (--object) or give a label topic (--labels-from)")
    streams, events = read_bag_streams(
        path, topics=topics, maps=maps, labels_from=labels_from, report=report
    )
    t_all = np.concatenate([s.t_ns for s in streams.values()])
    first, last = int(t_all.min()), int(t_all.max())
    if labels_from is not None:
        spans = _label_spans(events, last)
        if not spans:
            raise InputError("the label topic starts no trial", path=path, field=labels_from)
    elif trial_gap_s is not None:
        spans = _gap_spans(streams, trial_gap_s, contact_threshold)
        if not spans:
            raise InputError(
                f"no contact found (PDC never rises {contact_threshold:g} counts above its "
                "baseline); lower --contact-threshold or import the bag as one trial",
                path=path,
            )
    else:
        spans = [(first, last + 1, None)]
    sess_default = session or path.stem
    kept = 0
    sensor = "biotac" if any(k.startswith("biotac/") for k in streams) else "cyskin"
    for i, (lo, hi, labels) in enumerate(spans):
        labels = dict(labels or {})
        parts = {k: s for k, s in ((k, _cut(s, lo, hi)) for k, s in streams.items()) if len(s)}
        if not parts:
            continue
        kept += sum(len(s) for s in parts.values())
        obj = labels.pop("object", None) or object
        if obj is None:
            raise InputError(
                f"label message at t={lo} ns names no object (add 'object' or --object)",
                path=path,
                field=labels_from,
            )
        mov = labels.pop("movement", None) or movement or "unknown"
        morph = labels.pop("morphology", None) or morphology or NO_MORPHOLOGY
        sess = labels.pop("session", None) or sess_default
        name = labels.pop("trial", None) or f"{i:03d}"
        start = min(int(s.t_ns[0]) for s in parts.values())
        end = max(int(s.t_ns[-1]) for s in parts.values())
        yield Trial(
            trial_id=f"{sess}_{obj}_{name}",
            sensor=sensor,
            object=obj,
            movement=Movement(mov, "other", {}, (end - start) / 1e9),
            morphology=Morphology(morph),
            session=sess,
            labels={"object": obj, **labels},
            start_ns=start,
            streams=parts,
            source=source_str(path, Path(path).parent),
        )
    if report is not None:
        report.dropped_frames += sum(len(s) for s in streams.values()) - kept


def import_rosbag(
    paths: Sequence[str | os.PathLike[str]],
    out: str | os.PathLike[str],
    *,
    progress: Progress | None = None,
    **options: Any,
) -> tuple[ImportSummary, BagReport]:
    """Import one or more bags (a ``.bag`` file or a rosbag2 folder each) into one MCAP file;
    returns the summary and the report of what was left out."""
    paths = [Path(p) for p in paths]
    if not paths:
        raise InputError("no bag given")
    report = BagReport()
    summary = ImportSummary(importer="rosbag", source=",".join(map(str, paths)))

    def trials() -> Iterator[Trial]:
        with with_progress(paths, progress, len(paths), "bags") as bar:
            for p in bar:
                summary.files_read += 1
                yield from read_rosbag(p, report=report, **options)

    meta = {
        "importer": "tacticli.importers.rosbag",
        "source": ",".join(source_str(p, p.parent, digest=False) for p in paths),
        "file_count": len(paths),
        "timing": "log times are the bags' own receive times (wall clock)",
    }
    with Timer() as timer:
        write_counted(out, trials(), summary, metadata=meta)
    summary.seconds = timer.seconds
    return summary, report


__all__ = [
    "BagReport",
    "TopicMap",
    "import_rosbag",
    "read_bag_streams",
    "read_rosbag",
    "unplugged",
]
