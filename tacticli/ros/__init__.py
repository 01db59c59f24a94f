"""ROS message definitions shipped with tacticli, and the type stores that know them.

``msg/`` holds ``.msg`` files for the messages tacticli reads from bags made elsewhere
(``biotac_sensors/BioTacHand`` of the SynTouch/Penn driver, ``sr_robot_msgs/BiotacAll`` of the
Shadow hand) and for the ``tacticli_msgs`` it writes (``tacticli export ros2``). A bag that carries
its own definitions is decoded with those; the shipped ones serve bags that lack them.

The ``rosbags`` library (pure Python, no ROS install) does the (de)serialisation; it is imported
only when a bag is read or written.
"""

from __future__ import annotations

from functools import cache
from importlib import resources
from typing import TYPE_CHECKING, Literal

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

Flavour = Literal["ros1", "ros2"]

# ROS 1 bags are decoded with Noetic's standard types, ROS 2 bags with Humble's.
_STORES = {"ros1": "ROS1_NOETIC", "ros2": "ROS2_HUMBLE"}


def msg_files() -> dict[str, str]:
    """Every shipped definition: ``pkg/msg/Name`` -> the ``.msg`` text."""
    out: dict[str, str] = {}
    root = resources.files(__package__) / "msg"
    for pkg in sorted(p for p in root.iterdir() if p.is_dir()):
        for f in sorted(pkg.iterdir()):
            if f.name.endswith(".msg"):
                out[f"{pkg.name}/msg/{f.name[: -len('.msg')]}"] = f.read_text(encoding="utf-8")
    return out


@cache
def typestore(flavour: Flavour = "ros2") -> Typestore:
    """The standard ROS types of ``flavour`` plus every shipped definition (cached; do not
    register more types on it)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(getattr(Stores, _STORES[flavour]))
    types: dict = {}
    for name, text in msg_files().items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


__all__ = ["Flavour", "msg_files", "typestore"]
