"""tacticli sessions -> a ROS 2 bag (MCAP storage, CDR messages) that ``ros2 bag play``,
Foxglove, ``rosbags`` and ``mcap_ros2`` read.

Every stream keeps its tacticli topic (``/biotac/F0/frame``, ``/cyskin/0/taxels``,
``/robot/displacement``) with a ``tacticli_msgs`` type that has the protobuf schema's fields
(``tacticli/ros/msg/tacticli_msgs/*.msg``, shipped, and embedded in the bag); ``header.stamp`` is
the frame's host receive time and ``header.frame_id`` its stream. ``/tacticli/trial`` carries a
``tacticli_msgs/TrialEvent`` at each trial's start and end whose ``header_json`` is exactly the
JSON record of the session's trial channel, so labels and trial boundaries survive the trip.
Bag timestamps are the session's log times.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from tacticli.errors import InputError
from tacticli.fileio import output_error
from tacticli.records import Trial, dumps
from tacticli.store.writer import TRIAL_TOPIC, _index_of, topic_for

MSG_TYPES = {
    "tacticli.BioTacFrame": "tacticli_msgs/msg/BioTacFrame",
    "tacticli.CySkinFrame": "tacticli_msgs/msg/CySkinFrame",
    "tacticli.Displacement": "tacticli_msgs/msg/Displacement",
}
TRIAL_TYPE = "tacticli_msgs/msg/TrialEvent"


class _Builder:
    """Builds and serialises the messages of one trial."""

    def __init__(self, ts: Any) -> None:
        self.ts = ts
        self.Header = ts.types["std_msgs/msg/Header"]
        self.Time = ts.types["builtin_interfaces/msg/Time"]

    def header(self, t_ns: int, frame: str) -> Any:
        return self.Header(
            stamp=self.Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000),
            frame_id=frame,
        )

    def event(self, t_ns: int, event: str, trial_id: str, record: dict[str, Any]) -> bytes:
        msg = self.ts.types[TRIAL_TYPE](
            header=self.header(t_ns, "tacticli/trial"),
            event=event,
            trial_id=trial_id,
            header_json=dumps(record),
        )
        return self.ts.serialize_cdr(msg, TRIAL_TYPE)

    def frames(self, trial: Trial, stream: str) -> Iterable[tuple[int, bytes]]:
        _, schema = topic_for(stream)
        msgtype = MSG_TYPES[schema]
        cls = self.ts.types[msgtype]
        s = trial.streams[stream]
        dev_us = (s.t_ns if s.device_t_ns is None else s.device_t_ns) // 1000
        f = s.fields
        idx = _index_of(stream)
        for i in range(len(s)):
            t = int(s.t_ns[i])
            common = {
                "header": self.header(t, stream),
                "trial_id": trial.trial_id,
                "device_time_us": int(dev_us[i]),
            }
            if schema == "tacticli.BioTacFrame":
                msg = cls(
                    **common,
                    finger=idx,
                    electrodes=np.asarray(f["electrodes"][i], np.uint32),
                    pdc=int(f["pdc"][i]),
                    tac=int(f["tac"][i]),
                    tdc=int(f["tdc"][i]),
                    pac=np.asarray(f["pac"][i], np.uint32),
                )
            elif schema == "tacticli.CySkinFrame":
                msg = cls(**common, module=idx, taxels=np.asarray(f["taxels"][i], np.int32))
            else:
                unit, values = next((k[5:], v) for k, v in f.items() if k.startswith("disp_"))
                effort = f.get("effort")
                msg = cls(
                    **common,
                    values=np.atleast_1d(np.asarray(values[i], np.float64)),
                    unit=unit,
                    effort=np.zeros(0) if effort is None else np.atleast_1d(effort[i]),
                )
            yield t, self.ts.serialize_cdr(msg, msgtype)


def export_ros2(
    trials: Iterable[Trial],
    out: str | os.PathLike[str],
    *,
    on_trial: Callable[[Trial], None] | None = None,
) -> int:
    """Write ``trials`` as a ROS 2 bag folder ``out`` (MCAP storage); returns the trial count.

    Written into a temporary folder beside ``out`` and renamed at the end: a failed export
    leaves nothing that looks like a finished bag. ``out`` must not exist yet.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer

    from tacticli.ros import typestore

    out = Path(out)
    if out.exists():
        raise InputError("already exists; remove it or name a new folder", path=out)
    if not out.parent.is_dir():
        raise InputError("the folder it goes in does not exist", path=out.parent)
    ts = typestore("ros2")
    build = _Builder(ts)
    tmp = out.with_name(f".{out.name}.partial-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    n = 0
    try:
        with Writer(tmp, version=9, storage_plugin=StoragePlugin.MCAP) as w:
            conns: dict[str, Any] = {}

            def conn(topic: str, msgtype: str) -> Any:
                if topic not in conns:
                    conns[topic] = w.add_connection(topic, msgtype, typestore=ts)
                return conns[topic]

            trial_conn = conn(TRIAL_TOPIC, TRIAL_TYPE)
            for trial in trials:
                start = {"event": "start", **trial.header()}
                w.write(
                    trial_conn,
                    trial.start_ns,
                    build.event(trial.start_ns, "start", trial.trial_id, start),
                )
                rows: list[tuple[int, Any, bytes]] = []
                for stream in sorted(trial.streams):
                    topic, schema = topic_for(stream)
                    c = conn(topic, MSG_TYPES[schema])
                    rows.extend((t, c, data) for t, data in build.frames(trial, stream))
                rows.sort(key=lambda r: r[0])
                for t, c, data in rows:
                    w.write(c, t, data)
                end_ns = trial.end_ns
                footer = {
                    "event": "end",
                    "trial_id": trial.trial_id,
                    "end_ns": end_ns,
                    "frames": {k: len(s) for k, s in trial.streams.items()},
                }
                w.write(trial_conn, end_ns, build.event(end_ns, "end", trial.trial_id, footer))
                n += 1
                if on_trial is not None:
                    on_trial(trial)
        os.rename(tmp, out)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise output_error(exc, out, "cannot write the bag") from exc
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return n


__all__ = ["MSG_TYPES", "TRIAL_TYPE", "export_ros2"]
