"""Bags written with rosbags' own writers, for the importer's tests (ROS 1 and ROS 2)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from tacticli.ros import typestore

NS = 1_000_000_000
T0 = 1_700_000_000 * NS  # a real wall-clock time: importers must keep it


BIOTAC_HAND = "biotac_sensors/msg/BioTacHand"
BIOTAC_ALL = "sr_robot_msgs/msg/BiotacAll"
JOINT = "sensor_msgs/msg/JointState"
STRING = "std_msgs/msg/String"


def _time(ts: Any, ns: int) -> Any:
    return ts.types["builtin_interfaces/msg/Time"](sec=ns // NS, nanosec=ns % NS)


def _header(ts: Any, flavour: str, ns: int, frame: str = "") -> Any:
    h = ts.types["std_msgs/msg/Header"]
    if flavour == "ros1":
        return h(seq=0, stamp=_time(ts, ns), frame_id=frame)
    return h(stamp=_time(ts, ns), frame_id=frame)


def biotac_hand(ts: Any, flavour: str, ns: int, rows: list[dict[str, Any]]) -> Any:
    data = ts.types["biotac_sensors/msg/BioTacData"]
    items = [
        data(
            bt_serial=f"BT{i}",
            bt_position=r["position"],
            tdc_time=_time(ts, ns),
            tac_time=_time(ts, ns),
            pdc_time=_time(ts, ns),
            pac_time=_time(ts, ns),
            electrode_time=_time(ts, ns),
            tdc_data=r["tdc"],
            tac_data=r["tac"],
            pdc_data=r["pdc"],
            pac_data=np.asarray(r["pac"], np.uint16),
            electrode_data=np.asarray(r["electrodes"], np.uint16),
        )
        for i, r in enumerate(rows)
    ]
    return ts.types["biotac_sensors/msg/BioTacHand"](header=_header(ts, flavour, ns), bt_data=items)


def biotac_all(ts: Any, flavour: str, ns: int, rows: list[dict[str, Any]]) -> Any:
    bt = ts.types["sr_robot_msgs/msg/Biotac"]
    items = [
        bt(
            pac0=r["pac"][0],
            pac1=r["pac"][1],
            pdc=r["pdc"],
            tac=r["tac"],
            tdc=r["tdc"],
            electrodes=np.asarray(r["electrodes"], np.int16),
        )
        for r in rows
    ]
    return ts.types["sr_robot_msgs/msg/BiotacAll"](header=_header(ts, flavour, ns), tactiles=items)


def joint_state(ts: Any, flavour: str, ns: int, pos: list[float], eff: list[float]) -> Any:
    return ts.types["sensor_msgs/msg/JointState"](
        header=_header(ts, flavour, ns),
        name=[f"j{i}" for i in range(len(pos))],
        position=np.asarray(pos, np.float64),
        velocity=np.zeros(0),
        effort=np.asarray(eff, np.float64),
    )


def string(ts: Any, text: str) -> Any:
    return ts.types["std_msgs/msg/String"](data=text)


def float_array(ts: Any, values: list[float]) -> Any:
    layout = ts.types["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
    return ts.types["std_msgs/msg/Float64MultiArray"](
        layout=layout, data=np.asarray(values, np.float64)
    )


def write_bag(
    path: Path, flavour: str, messages: list[tuple[str, str, int, Any]], storage: str = "sqlite3"
) -> Path:
    """``messages``: (topic, msgtype, log time ns, message) in any order."""
    ts = typestore(flavour)
    if flavour == "ros1":
        from rosbags.rosbag1 import Writer

        writer = Writer(path)
        serialize = ts.serialize_ros1
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer(path, version=9, storage_plugin=plugin)
        serialize = ts.serialize_cdr
    conns: dict[str, Any] = {}
    with writer:
        for topic, msgtype, t, msg in sorted(messages, key=lambda m: m[2]):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(conns[topic], t, serialize(msg, msgtype))
    return path
