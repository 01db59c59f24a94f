"""BioTac CSV logs in the layout they are published in, written (``acquire sim biotac --format
csv``): what ``tacticli import csv --sensor biotac`` reads back exactly."""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from tacticli.errors import InputError
from tacticli.records import Trial

BIOTAC_LOG_COLUMNS = (
    ["timestamp", "tdc", "tac", "pdc"]
    + [f"pac{i}" for i in range(1, 23)]
    + [f"ele{i}" for i in range(1, 20)]
)


def write_biotac_csv(trial: Trial, path: str | os.PathLike[str], stream: str = "biotac/F0") -> Path:
    """One trial as BioTac CSV logs are published: ``timestamp`` (epoch seconds, 9 decimals, the
    device time when the trial has one), tdc, tac, pdc, pac1..22, ele1..19, and a trailing comma
    on every row. ``import csv --sensor biotac`` reads it back exactly."""
    s = trial.streams.get(stream)
    if s is None:
        raise InputError(f"trial {trial.trial_id} has no {stream} stream", field="stream")
    t = np.asarray(s.device_t_ns if s.device_t_ns is not None else s.t_ns, np.int64)
    cols = np.column_stack(
        [
            np.asarray(s["tdc"]).reshape(-1, 1),
            np.asarray(s["tac"]).reshape(-1, 1),
            np.asarray(s["pdc"]).reshape(-1, 1),
            np.asarray(s["pac"]).reshape(len(t), -1),
            np.asarray(s["electrodes"]).reshape(len(t), -1),
        ]
    ).astype(np.int64)
    if cols.shape[1] != len(BIOTAC_LOG_COLUMNS) - 1:
        raise InputError(
            f"trial {trial.trial_id}: expected 22 PAC and 19 electrode values per frame",
            field=stream,
        )
    stamps = [f"{v // 1_000_000_000}.{v % 1_000_000_000:09d}" for v in t.tolist()]
    body = "\n".join(
        f"{ts}," + ",".join(map(str, row)) + ","
        for ts, row in zip(stamps, cols.tolist(), strict=True)
    )
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(",".join(BIOTAC_LOG_COLUMNS) + "\n" + body + "\n", encoding="utf-8")
    return out


def write_biotac_logs(
    trials: Iterable[Trial], folder: str | os.PathLike[str], on_trial: Any = None
) -> list[Path]:
    """Per-trial logs ``<folder>/<object>/<object>_<session>-<movement>-<n>_bio.csv`` (n counts
    the object's trials of that movement and session from 01): ``--labels
    '{object}/{object}_{trial}_bio.csv'`` reads the object, ``'{object}/{object}_{session}-
    {movement}-{trial}_bio.csv'`` the session and movement too."""
    root = Path(folder)
    if root.suffix.lower() == ".mcap":
        raise InputError("CSV logs go to a folder, not a .mcap file", path=root, field="--output")
    counts: dict[tuple[str, str, str], int] = {}
    paths = []
    for t in trials:
        key = (t.object, t.session, t.movement.id)
        counts[key] = counts.get(key, 0) + 1
        name = f"{t.object}_{t.session}-{t.movement.id}-{counts[key]:02d}_bio.csv"
        paths.append(write_biotac_csv(t, root / t.object / name))
        if on_trial is not None:
            on_trial()
    return paths
