"""A Foxglove layout for tacticli sessions (``docs/foxglove-layout.json``).

Foxglove opens a session's MCAP file as it is: the protobuf schemas are in the file. This layout
plots a BioTac session (PDC, TAC/TDC, the PAC samples and the electrodes of finger F0, the
gripper's displacement) and a CySkin session (the seven taxels of module 0), with a table of
the trial records. ``python -m tacticli.foxglove > docs/foxglove-layout.json`` rewrites it; the
foxglove SDK (``pip install foxglove-sdk``) is only needed for that.

Times: Foxglove places messages by their log time. Sessions keep the source's wall-clock times
where it has them (ROS bags, live acquisition, CSV logs with epoch timestamps); PHAC-2 ``.mat``
files and Scimeca's HDF5 touches carry none, so their trials start at 0 (1970 in Foxglove) and
each file's ``tacticli.session`` metadata says so under ``timing``.
"""

from __future__ import annotations

import json
from typing import Any

BIOTAC = "/biotac/F0/frame"
CYSKIN = "/cyskin/0/taxels"
DISPLACEMENT = "/robot/displacement"
TRIAL = "/tacticli/trial"
N_ELECTRODES_SHOWN = 4
N_TAXELS = 7


def series(path: str, label: str) -> dict[str, Any]:
    return {"value": path, "label": label, "timestamp_method": "receiveTime"}


def plots() -> dict[str, list[dict[str, Any]]]:
    """Plot title -> its series (message paths); the layout and its test share this table."""
    return {
        "BioTac F0: PDC": [series(f"{BIOTAC}.pdc", "pdc")],
        "BioTac F0: TAC, TDC": [series(f"{BIOTAC}.tac", "tac"), series(f"{BIOTAC}.tdc", "tdc")],
        "BioTac F0: PAC (first sample of each frame)": [series(f"{BIOTAC}.pac[0]", "pac1")],
        "BioTac F0: electrodes": [
            series(f"{BIOTAC}.electrodes[{i}]", f"E{i + 1}") for i in range(N_ELECTRODES_SHOWN)
        ],
        "Displacement": [series(f"{DISPLACEMENT}.values[0]", "displacement")],
        "CySkin module 0: taxels": [
            series(f"{CYSKIN}.taxels[{i}]", f"taxel{i + 1}") for i in range(N_TAXELS)
        ],
    }


def layout_json() -> str:
    """The layout as Foxglove's JSON (needs the foxglove SDK)."""
    from foxglove import layouts as fl

    panels = [
        fl.PlotPanel(
            title=title,
            config=fl.PlotConfig(
                paths=[fl.PlotSeries(**s) for s in paths], show_legend=True, legend_display="top"
            ),
        )
        for title, paths in plots().items()
    ]
    biotac = fl.SplitContainer(
        direction="column", items=[fl.SplitItem(content=p) for p in panels[:5]]
    )
    right = fl.SplitContainer(
        direction="column",
        items=[
            fl.SplitItem(content=panels[5], proportion=2),
            fl.SplitItem(
                content=fl.RawMessagesPanel(config=fl.RawMessagesConfig(topic_path=TRIAL))
            ),
        ],
    )
    layout = fl.Layout(
        content=fl.SplitContainer(
            direction="row", items=[fl.SplitItem(content=biotac), fl.SplitItem(content=right)]
        )
    )
    return json.dumps(json.loads(layout.to_json()), indent=2) + "\n"


if __name__ == "__main__":
    print(layout_json(), end="")
