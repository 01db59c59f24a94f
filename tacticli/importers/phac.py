"""PHAC-2 ``.mat`` files (BioTac fingers on a PR2 gripper) -> tacticli sessions.

One MAT v5 file per trial, named ``{name}_{id}_{trial}_{PROCEDURE}.mat`` (e.g.
``acrylic_211_07_HOLD.mat``). Per finger ``F0``/``F1``: ``F*Electrodes`` (19, T), ``F*pac``
(22, T: 22 PAC samples per 10 ms frame, 2.2 kHz), ``F*pdc``/``F*tac``/``F*tdc`` (1, T), raw
uint16 ADC values; gripper ``JEff`` (effort), ``JPos`` (position, m), ``JVel`` (velocity; the
Displacement schema has no velocity field, so it is not imported). Frames are 100 Hz;
T = 1000 (10 s), except ``black_foam_110_08`` with 1001 frames.

Streams: ``biotac/F0`` and ``biotac/F1`` (electrodes (T, 19), pdc, tac, tdc (T,), pac (T, 22),
uint16, bit exact) and ``robot/displacement`` (``disp_m`` (T, 1) = JPos and ``effort`` (T, 1) =
JEff, float64 as stored: no unit conversion, so they round-trip bit exactly).

Labels: ``object`` (``acrylic_211``, also ``Trial.object``), ``name`` (``acrylic``), ``object_id``
(``211``) and, for the objects in ``COMPLIANCE``, ``compliance`` = rigid | soft. That table is
ours, from what the objects are (acrylic block and steel vase do not deform under a gripper;
foams, sponges and a flour sack do); objects not in it get no compliance label.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import scipy.io
from scipy.io.matlab import MatReadError

from tacticli.errors import FormatError, InputError
from tacticli.importers import (
    ImportSummary,
    Progress,
    Timer,
    source_str,
    with_progress,
    write_counted,
)
from tacticli.records import (
    BIOTAC_FRAME_HZ,
    BIOTAC_N_ELECTRODES,
    BIOTAC_N_PAC,
    Movement,
    Stream,
    Trial,
)

DATASET = "phac2-hold"
SOURCE_URL = "https://github.com/arahosu/cvpr_imperial2"
SENSOR = "biotac"
FINGERS = ("F0", "F1")
DISPLACEMENT = "robot/displacement"
FRAME_PERIOD_NS = round(1e9 / BIOTAC_FRAME_HZ)  # 10 ms
TRIAL_GAP_NS = 1_000_000_000  # trials placed back to back with 1 s between them (order unknown)

COMPLIANCE: dict[str, str] = {
    "acrylic": "rigid",
    "steel_vase": "rigid",
    "black_foam": "soft",
    "car_sponge": "soft",
    "kitchen_sponge": "soft",
    "flour_sack": "soft",
}

# Nominal robot time of a procedure (the movement's cost); others: the trial's own length.
DURATION_S = {"hold": 10.0}

# PHAC-2 exploratory procedures -> movement kind
_KINDS = {
    "hold": "hold",
    "squeeze": "press",
    "tap": "press",
    "slide": "slide",
    "slide_5cm": "slide",
}

_NAME = re.compile(
    r"(?P<name>.+?)(?:_(?P<id>\d{3,}))?_(?P<trial>\d+)_(?P<ep>[A-Za-z][A-Za-z0-9_]*)"
)


def parse_name(path: str | os.PathLike[str]) -> dict[str, str]:
    """``acrylic_211_07_HOLD.mat`` -> name, id, object, trial, procedure."""
    p = Path(path)
    m = _NAME.fullmatch(p.stem)
    if m is None:
        raise FormatError("expected a file name {object}_{id}_{trial}_{PROCEDURE}.mat", path=p)
    name, oid = m.group("name"), m.group("id") or ""
    return {
        "name": name,
        "object_id": oid,
        "object": f"{name}_{oid}" if oid else name,
        "trial": m.group("trial"),
        "procedure": m.group("ep").lower(),
    }


def _array(mat: dict[str, Any], key: str, rows: int, dtype: Any, path: Path) -> np.ndarray:
    if key not in mat:
        raise FormatError(
            f"missing variable (expected {dtype.__name__} ({rows}, T))", path=path, field=key
        )
    a = mat[key]
    if not isinstance(a, np.ndarray) or a.ndim != 2 or a.shape[0] != rows or a.dtype != dtype:
        got = f"{getattr(a, 'dtype', type(a).__name__)} {getattr(a, 'shape', '')}"
        raise FormatError(
            f"expected {np.dtype(dtype).name} ({rows}, T), got {got}", path=path, field=key
        )
    return a


def read_mat(path: str | os.PathLike[str]) -> dict[str, Stream]:
    """The streams of one PHAC-2 trial, arrays exactly as stored (relative times from 0)."""
    path = Path(path)
    try:
        mat = scipy.io.loadmat(path)
    except FileNotFoundError as exc:
        raise InputError("no such file", path=path) from exc
    except (MatReadError, ValueError, TypeError, OSError, NotImplementedError) as exc:
        raise FormatError(f"not a readable MAT v5 file ({exc})", path=path) from exc
    n: int | None = None

    def frames(key: str, rows: int, dtype: Any) -> np.ndarray:
        nonlocal n
        a = _array(mat, key, rows, dtype, path)
        if n is None:
            n = a.shape[1]
        elif a.shape[1] != n:
            raise FormatError(
                f"expected {n} frames like the other variables, got {a.shape[1]}",
                path=path,
                field=key,
            )
        return np.ascontiguousarray(a.T)

    fields: dict[str, dict[str, np.ndarray]] = {}
    for f in FINGERS:
        fields[f"biotac/{f}"] = {
            "electrodes": frames(f"{f}Electrodes", BIOTAC_N_ELECTRODES, np.uint16),
            "pdc": frames(f"{f}pdc", 1, np.uint16)[:, 0],
            "tac": frames(f"{f}tac", 1, np.uint16)[:, 0],
            "tdc": frames(f"{f}tdc", 1, np.uint16)[:, 0],
            "pac": frames(f"{f}pac", BIOTAC_N_PAC, np.uint16),
        }
    fields[DISPLACEMENT] = {
        "disp_m": frames("JPos", 1, np.float64),
        "effort": frames("JEff", 1, np.float64),
    }
    t = np.arange(n or 0, dtype=np.int64) * FRAME_PERIOD_NS
    return {k: Stream(t_ns=t, fields=v) for k, v in fields.items()}


def mat_files(src: str | os.PathLike[str]) -> list[Path]:
    """A ``.mat`` file, or every ``*.mat`` in a folder (sorted by name)."""
    src = Path(src)
    if not src.exists():
        raise InputError("no such file or folder", path=src)
    if src.is_file():
        return [src]
    files = sorted(src.glob("*.mat"))
    if not files:
        raise InputError("folder holds no .mat files", path=src)
    return files


def read_trial(
    path: Path, start_ns: int, session: str, root: str | os.PathLike[str] | None = None
) -> Trial:
    info = parse_name(path)
    rel = read_mat(path)
    streams = {k: Stream(t_ns=start_ns + s.t_ns, fields=s.fields) for k, s in rel.items()}
    n = len(next(iter(rel.values())))
    proc = info["procedure"]
    labels = {"object": info["object"], "name": info["name"]}
    if info["object_id"]:
        labels["object_id"] = info["object_id"]
    if info["name"] in COMPLIANCE:
        labels["compliance"] = COMPLIANCE[info["name"]]
    return Trial(
        trial_id=f"{info['object']}_{info['trial']}",
        sensor=SENSOR,
        object=info["object"],
        movement=Movement(
            proc, _KINDS.get(proc, "other"), {}, DURATION_S.get(proc, n * FRAME_PERIOD_NS / 1e9)
        ),
        session=session,
        labels=labels,
        start_ns=start_ns,
        streams=streams,
        source=source_str(path, root or Path(path).parent),
    )


def read_phac(
    src: str | os.PathLike[str], *, session: str | None = None, files: Sequence[Path] | None = None
) -> Iterator[Trial]:
    """Trials of a PHAC-2 folder (or one file), by file name; placed back to back in time."""
    files = mat_files(src) if files is None else files
    sess = session or (Path(src).name if Path(src).is_dir() else Path(src).parent.name)
    root = Path(src) if Path(src).is_dir() else Path(src).parent
    start = 0
    for f in files:
        t = read_trial(f, start, sess, root)
        yield t
        start = t.end_ns + FRAME_PERIOD_NS + TRIAL_GAP_NS


def import_phac(
    src: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    session: str | None = None,
    progress: Progress | None = None,
) -> ImportSummary:
    """Import a PHAC-2 folder of ``.mat`` files into one MCAP session file."""
    src, out = Path(src), Path(out)
    files = mat_files(src)
    if out.is_dir():
        out = out / f"{src.stem}.mcap"
    summary = ImportSummary(importer="phac", source=str(src), files_read=len(files))
    meta = {
        "sensor": SENSOR,
        "source_dataset": DATASET,
        "source_url": SOURCE_URL,
        "source": source_str(src, src, digest=False),
        "importer": "tacticli.importers.phac",
        "file_count": len(files),
        "rates_hz": {f"biotac/{f}": BIOTAC_FRAME_HZ for f in FINGERS}
        | {DISPLACEMENT: BIOTAC_FRAME_HZ},
        "pac_per_frame": BIOTAC_N_PAC,
        "timing": "100 Hz frames from 0 per trial; trials back to back 1 s apart (order by name)",
    }
    with (
        Timer() as timer,
        with_progress(
            read_phac(src, session=session, files=files), progress, len(files), "phac"
        ) as bar,
    ):
        write_counted(out, bar, summary, metadata=meta)
    summary.seconds = timer.seconds
    return summary
