"""Scimeca, Maiolino & Iida 2020 HDF5 recordings (CySkin, 7 taxels) -> tacticli sessions.

Layout (public repository lucascimeca/morph_action_co-opt, folder ``data/``): a folder
``experiment_N`` holds ``experiment_info.json`` and one HDF5 file per touch,
``{object}_{action}_{sample}.h5``, whose dataset ``data`` is int32 of shape
(sensing_resolution, 1, 1, 7) = (4, 1, 1, 7): four tactile images of 7 taxels, raw values
exactly as stored (the authors subtract the first frame only when they load the data, so the
files are not baseline-subtracted; tacticli keeps them as they are).

What the authors' code (``src/main.py``, ``src/touchexperiment.py``) tells us, and how it maps:

- ``actions`` entries are ``[id, etas, alphas, morphology]``; the robot's velocity on each axis is
  ``-alpha * eta * sin(eta * t)``, so ``etas`` are angular frequencies (rad/s) and ``alphas``
  amplitudes (m). (The shared datasets README calls them the other way round.) Movement params:
  ``Ax, Ay, Az`` in mm (alpha x 1000, rounded to 1e-9 mm to drop ``np.arange`` noise) and
  ``wx, wy, wz`` in rad/s. Rotational terms are kept (``Arx``... in rad, ``wrx``...) only when
  non-zero.
- Action ids run over morphology x movement (9 movements per morphology). A tacticli Movement is
  the motion alone: ``a0`` ... ``a8`` (the position of the action within its morphology block),
  and the morphology is separate (``0mm``, ``3mm``, ``5mm``), so that the pair
  ``a4@3mm`` is the paper's morphology-action pair and a session has 9 x 3 = 27 pairs. Movement
  ids are per session: ``a0`` in experiment_0 and in experiment_1 have different amplitudes
  (the params say so; do not pool sessions by movement id).
- ``motion_stack`` is a stack: ``Brain.get_motion`` pops from its end, so touches were recorded in
  the reverse of the stored list (0 mm first, then 3 mm, then 5 mm, matching the prompts to swap
  the filter). Trials are emitted in that recording order.
- Timing is inferred, not recorded: a touch lasts ``palpation_duration`` = 2 s and is sampled
  ``sensing_resolution`` = 4 times, so frames are 0.5 s apart (t = 0, 0.5, 1.0, 1.5 s from contact).
  Touches are placed ``TRIAL_SPACING_NS`` = 14 s apart (2 s touch + the 12 s rest of the authors'
  protocol; travel time is unknown), so ``start_ns // TRIAL_SPACING_NS`` is the recording index.
"""

from __future__ import annotations

import itertools
import json
import os
import re
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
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
from tacticli.records import Morphology, Movement, Stream, Trial

DATASET = "scimeca2020"
SOURCE_URL = "https://github.com/lucascimeca/morph_action_co-opt"
SENSOR = "cyskin"
STREAM = "cyskin/0"
INFO_FILE = "experiment_info.json"
TOUCH_DURATION_S = 2.0
FRAME_PERIOD_NS = 500_000_000  # inferred: 2 s touch / 4 samples
TRIAL_SPACING_NS = 14_000_000_000  # inferred: 2 s touch + 12 s rest

GEOMETRY = {"r": "round", "s": "edged"}
TEXTURE = {"r": "rough", "s": "smooth"}
STIFFNESS = {"h": "hard", "s": "soft"}
_TRANSLATION = ("x", "y", "z")
_ROTATION = ("rx", "ry", "rz")


def object_labels(name: str, *, path: object = None) -> dict[str, str]:
    """Task labels of an object name such as ``rsh`` -> round, smooth, hard."""
    if (
        len(name) != 3
        or name[0] not in GEOMETRY
        or name[1] not in TEXTURE
        or name[2] not in STIFFNESS
    ):
        raise FormatError(
            f"object {name!r}: expected 3 letters geometry (r|s), texture (r|s), stiffness (h|s)",
            path=path,
            field="objects",
        )
    return {
        "object": name,
        "geometry": GEOMETRY[name[0]],
        "texture": TEXTURE[name[1]],
        "stiffness": STIFFNESS[name[2]],
    }


def morphology(mid: str) -> Morphology:
    """``0mm`` / ``3mm`` / ``5mm``: the dielectric filter's conical protrusion height."""
    m = re.fullmatch(r"(\d+(?:\.\d+)?)mm", mid)
    if m is None:
        return Morphology(mid, "")
    h = m.group(1)
    return Morphology(
        mid,
        f"2 mm elastomer layer with {h} mm conical protrusions at 2 mm pitch"
        if float(h) > 0
        else "2 mm flat elastomer layer (0 mm protrusions)",
    )


def _params(etas: Sequence[float], alphas: Sequence[float]) -> dict[str, float]:
    p: dict[str, float] = {}
    for i, ax in enumerate(_TRANSLATION):
        p[f"A{ax}"] = round(float(alphas[i]) * 1000.0, 9)
    for i, ax in enumerate(_TRANSLATION):
        p[f"w{ax}"] = float(etas[i])
    for i, ax in enumerate(_ROTATION, start=3):
        if i < len(alphas) and (alphas[i] or etas[i]):
            p[f"A{ax}"] = float(alphas[i])
            p[f"w{ax}"] = float(etas[i])
    return p


@dataclass(frozen=True)
class Experiment:
    """One ``experiment_N`` folder: its actions and its recording order."""

    folder: Path
    session: str
    frame_shape: tuple[int, ...]
    movements: Mapping[int, Movement]  # action id -> movement (without morphology)
    morphologies: Mapping[int, Morphology]  # action id -> morphology
    order: Sequence[tuple[str, int, int]]  # (object, action id, sample), as recorded

    @property
    def n_trials(self) -> int:
        return len(self.order)

    def file(self, obj: str, action: int, sample: int) -> Path:
        return self.folder / f"{obj}_{action}_{sample}.h5"


def _field(info: Mapping[str, Any], key: str, path: Path) -> Any:
    if key not in info:
        raise FormatError(f"missing key {key!r}", path=path, field=key)
    return info[key]


def load_experiment(folder: str | os.PathLike[str], session: str | None = None) -> Experiment:
    """Parse ``experiment_info.json`` of one experiment folder (no HDF5 file is opened)."""
    folder = Path(folder)
    info_path = folder / INFO_FILE
    if not info_path.is_file():
        raise FormatError(
            f"expected an experiment_N folder holding {INFO_FILE}", path=folder, field=INFO_FILE
        )
    try:
        info = json.loads(info_path.read_text())
    except (OSError, ValueError) as exc:
        raise FormatError(f"not readable JSON: {exc}", path=info_path) from exc

    actions = _field(info, "actions", info_path)
    res = int(_field(info, "sensing_resolution", info_path))
    skin = [int(v) for v in _field(info, "skin_shape", info_path)]
    objects = [str(o) for o in _field(info, "objects", info_path)]
    stack = _field(info, "motion_stack", info_path)
    for o in objects:
        object_labels(o, path=info_path)

    by_morph: dict[str, list[tuple[int, dict[str, float]]]] = {}
    morphs: dict[int, Morphology] = {}
    for i, a in enumerate(actions):
        try:
            aid, etas, alphas, mid = int(a[0]), a[1], a[2], str(a[3])
            params = _params(etas, alphas)
        except (TypeError, ValueError, IndexError) as exc:
            raise FormatError(
                "expected [id, frequencies, amplitudes, morphology]",
                path=info_path,
                field=f"actions[{i}]",
            ) from exc
        by_morph.setdefault(mid, []).append((aid, params))
        morphs[aid] = morphology(mid)

    # Movement = position within the morphology block, if every block lists the same motions.
    blocks = [sorted(v, key=lambda x: x[0]) for v in by_morph.values()]
    same = len({len(b) for b in blocks}) == 1 and all(
        [p for _, p in b] == [p for _, p in blocks[0]] for b in blocks
    )
    movements: dict[int, Movement] = {}
    for b in blocks:
        for k, (aid, params) in enumerate(b):
            mid = f"a{k}" if same else f"a{aid}"
            movements[aid] = Movement(mid, "sinusoid", params, TOUCH_DURATION_S)

    order: list[tuple[str, int, int]] = []
    for i, entry in enumerate(reversed(stack)):
        try:
            obj, aid, sample = str(entry[0]), int(entry[2][0]), int(entry[3])
        except (TypeError, ValueError, IndexError) as exc:
            raise FormatError(
                "expected [object, position, action, sample]",
                path=info_path,
                field=f"motion_stack[{len(stack) - 1 - i}]",
            ) from exc
        if aid not in movements or obj not in objects:
            raise FormatError(
                f"unknown action {aid} or object {obj!r}",
                path=info_path,
                field=f"motion_stack[{len(stack) - 1 - i}]",
            )
        order.append((obj, aid, sample))
    if len(set(order)) != len(order):
        raise FormatError("a touch is listed twice", path=info_path, field="motion_stack")
    return Experiment(
        folder=folder,
        session=session or folder.name,
        frame_shape=(res, *skin),
        movements=movements,
        morphologies=morphs,
        order=order,
    )


def experiment_folders(src: str | os.PathLike[str]) -> list[Path]:
    """``src`` itself if it is an experiment, else its ``experiment_*`` subfolders (by number)."""
    src = Path(src)
    if not src.exists():
        raise InputError("no such folder", path=src)
    if not src.is_dir():
        raise InputError("expected a folder (experiment_N or its parent)", path=src)
    if (src / INFO_FILE).is_file():
        return [src]
    subs = [p for p in src.iterdir() if p.is_dir() and (p / INFO_FILE).is_file()]
    if not subs:
        raise FormatError(
            f"expected an experiment_N folder holding {INFO_FILE}, or a folder of them",
            path=src,
            field=INFO_FILE,
        )

    def key(p: Path) -> tuple[int, str]:
        m = re.search(r"(\d+)$", p.name)
        return (int(m.group(1)) if m else -1, p.name)

    return sorted(subs, key=key)


def read_touch(path: Path, shape: tuple[int, ...]) -> np.ndarray:
    """The (T, taxels) int32 frames of one touch file, values exactly as stored."""
    try:
        with h5py.File(path, "r") as f:
            try:
                data = f["data"][()]
            except KeyError:
                raise FormatError(
                    f"expected an int32 dataset 'data' of shape {shape}", path=path, field="data"
                ) from None
    except FileNotFoundError as exc:
        raise FormatError("file listed in motion_stack is missing", path=path) from exc
    except OSError as exc:
        raise FormatError(f"not a readable HDF5 file ({exc})", path=path) from exc
    if data.shape != shape or not np.issubdtype(data.dtype, np.integer):
        raise FormatError(
            f"expected int32 of shape {shape}, got {data.dtype} of shape {data.shape}",
            path=path,
            field="data",
        )
    frames = data.reshape(shape[0], -1)
    if frames.dtype != np.int32:
        if np.any(frames != frames.astype(np.int32)):
            raise FormatError("values do not fit in int32", path=path, field="data")
        frames = frames.astype(np.int32)
    return frames


def _extra_files(exp: Experiment) -> list[tuple[str, int, int]]:
    """Touch files present in the folder but missing from motion_stack (kept, after the rest)."""
    listed = {exp.file(*o).name for o in exp.order}
    extra = []
    for p in sorted(exp.folder.glob("*.h5")):
        if p.name in listed:
            continue
        m = re.fullmatch(r"([a-z]{3})_(\d+)_(\d+)\.h5", p.name)
        if m is None or int(m.group(2)) not in exp.movements:
            raise FormatError("expected a name {object}_{action}_{sample}.h5", path=p)
        extra.append((m.group(1), int(m.group(2)), int(m.group(3))))
    return extra


def touches(exp: Experiment) -> list[tuple[str, int, int]]:
    """Every touch of an experiment in recording order."""
    return [*exp.order, *_extra_files(exp)]


def read_experiment(
    exp: Experiment,
    order: Sequence[tuple[str, int, int]] | None = None,
    root: str | os.PathLike[str] | None = None,
) -> Iterator[Trial]:
    """Trials of one experiment in recording order; start_ns = recording index x 14 s.
    Sources are recorded relative to ``root`` (default: the experiment's folder)."""
    steps = np.arange(exp.frame_shape[0], dtype=np.int64) * FRAME_PERIOD_NS
    label_cache: dict[str, dict[str, str]] = {}
    root = exp.folder if root is None else root
    for k, (obj, aid, sample) in enumerate(touches(exp) if order is None else order):
        path = exp.file(obj, aid, sample)
        frames = read_touch(path, exp.frame_shape)
        if obj not in label_cache:
            label_cache[obj] = object_labels(obj)
        labels = label_cache[obj]
        start = k * TRIAL_SPACING_NS
        yield Trial(
            trial_id=f"{exp.session}/{path.stem}",
            sensor=SENSOR,
            object=obj,
            movement=exp.movements[aid],
            morphology=exp.morphologies[aid],
            session=exp.session,
            labels=labels,
            start_ns=start,
            streams={STREAM: Stream(t_ns=start + steps, fields={"taxels": frames})},
            source=source_str(path, root),
        )


def read_scimeca(src: str | os.PathLike[str]) -> Iterator[Trial]:
    """Every trial of an experiment folder, or of each experiment under a parent folder."""
    for folder in experiment_folders(src):
        yield from read_experiment(load_experiment(folder), root=src)


def recording_index(trial: Trial) -> int:
    """Position of a scimeca trial in its session's recording order (0 = first touch)."""
    return int(trial.start_ns) // TRIAL_SPACING_NS


def _metadata(src: Path, exps: Iterable[Experiment], n_files: int) -> dict[str, Any]:
    exps = list(exps)
    return {
        "sensor": SENSOR,
        "source_dataset": DATASET,
        "source_url": SOURCE_URL,
        "source": source_str(src, src, digest=False),
        "importer": "tacticli.importers.scimeca",
        "file_count": n_files,
        "sessions": [e.session for e in exps],
        "rates_hz": {STREAM: 1e9 / FRAME_PERIOD_NS},
        "timing": "inferred: 4 frames 0.5 s apart per 2 s touch; touches 14 s apart",
        "recording_order": "reverse of motion_stack (the authors pop from its end)",
    }


def import_scimeca(
    src: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    progress: Progress | None = None,
) -> ImportSummary:
    """Import one experiment folder, or every experiment under a parent folder.

    ``out`` ending in ``.mcap`` -> one file holding every session; any other ``out`` is a
    folder that receives one ``<session>.mcap`` per experiment (DESIGN §4: one file per session).
    """
    src, out = Path(src), Path(out)
    exps = [load_experiment(f) for f in experiment_folders(src)]
    plans = [(e, touches(e)) for e in exps]
    total = sum(len(o) for _, o in plans)
    summary = ImportSummary(importer="scimeca", source=str(src), files_read=total)
    single = out.suffix.lower() == ".mcap"
    if not single and out.exists() and not out.is_dir():
        raise InputError("expected a folder or a .mcap file name for the output", path=out)

    def trials() -> Iterator[Trial]:
        for e, order in plans:
            yield from read_experiment(e, order, root=src)

    with Timer() as timer, with_progress(trials(), progress, total, "scimeca") as bar:
        if single:
            write_counted(out, bar, summary, metadata=_metadata(src, exps, total))
        else:
            by_session = {e.session: (e, len(o)) for e, o in plans}
            for session, group in itertools.groupby(bar, key=lambda t: t.session):
                e, n = by_session[session]
                write_counted(
                    out / f"{session}.mcap", group, summary, metadata=_metadata(src, [e], n)
                )
    summary.seconds = timer.seconds
    return summary
