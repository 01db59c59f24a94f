"""The step cache in ``<output>/.cache``: what a step's key is made of, and its entries.

A step is served from the cache only when all of this holds, else it reruns:

- the key matches: tacticli's version, the step's kind and options, the keys of the earlier steps
  it reads and the *content* (SHA-256) of every input file or folder it names;
- the entry ``<id>-<key>.npz`` hashes to the SHA-256 recorded beside it in ``<id>-<key>.sha256``
  (a flipped bit anywhere, summary included, is a miss);
- every file the step wrote exists inside this output folder with the content hash recorded
  when it was written (paths are relative to the output folder, so a copied folder works and a
  changed or deleted file is rebuilt).

Entries hold data, never code: one ``.npz`` (read with ``allow_pickle=False``) with the arrays
of the step's result and a JSON tree of everything else. Objects in the tree are rebuilt only
from a fixed table of tacticli's record classes (:data:`_RECORDS`); nothing in an entry names
code to import or call.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import io
import json
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import tacticli
from tacticli.errors import TacticliError
from tacticli.fileio import write_atomic
from tacticli.recipes.spec import STEP_KINDS, RunContext, Step, inside, output_problem, resolve_path

FORMAT = 1  # bump when the entry layout changes: old entries then miss
_META = "__entry__"
_HEX64 = re.compile(r"[0-9a-f]{64}")


@dataclass(frozen=True)
class Hit:
    """A step served from the cache: its result, report summary and files (relative names)."""

    result: Any
    summary: Any
    files: list[str]


class Uncacheable(Exception):
    """A result holds something the entry format does not store; the step is simply not cached."""


# --------------------------------------------------------------------------------------- keys


def file_digest(path: Path) -> str:
    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def fingerprint(path: Path) -> str:
    """SHA-256 of a file's content, or of a folder's files (relative names and contents)."""
    if path.is_file():
        return "file:" + file_digest(path)
    if path.is_dir():
        h = hashlib.sha256()
        for f in sorted(f for f in path.rglob("*") if f.is_file()):
            h.update(f"{f.relative_to(path).as_posix()}\0{file_digest(f)}\n".encode())
        return "dir:" + h.hexdigest()
    return "missing"


def _inputs(ctx: RunContext, step: Step) -> dict[str, Any]:
    """What each option reads: an earlier step's key, or the content of the file it names."""
    base = Path(ctx.recipe.path).parent
    opts = STEP_KINDS[step.kind].options_for(step.params)
    out: dict[str, Any] = {}
    for name, value in sorted(step.params.items()):
        if name in opts and opts[name].writes:
            continue
        values = value if isinstance(value, list) else [value]
        seen = []
        for v in values:
            if not isinstance(v, str) or not v:
                continue
            if v in ctx.keys:
                seen.append(("step", ctx.keys[v]))
                continue
            p = resolve_path(v, base)
            if p.exists():  # any option naming a file (input, objects, beliefs...) is read
                seen.append(("file", fingerprint(p)))
        if seen:
            out[name] = seen
    return out


def step_key(ctx: RunContext, step: Step) -> str:
    """Hash of tacticli's version, the step's kind and options, and what it reads."""
    blob = json.dumps(
        {
            "v": tacticli.__version__,
            "format": FORMAT,
            "kind": step.kind,
            "params": step.params,
            "inputs": _inputs(ctx, step),
        },
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


# ------------------------------------------------------------------------------ result codec


# the only classes an entry may rebuild: tacticli's frozen records and step results, each
# imported only when an entry holds one (a cached acquire step need not import scikit-learn)
_RECORDS: dict[str, str] = {
    **dict.fromkeys(("Trial", "Stream", "Movement", "Morphology"), "tacticli.records"),
    "FeatureTable": "tacticli.features",
    "PairBeliefs": "tacticli.beliefs",
    "RankedPair": "tacticli.explore",
    **dict.fromkeys(("Evaluation", "PairScore"), "tacticli.evaluate"),
    **dict.fromkeys(
        ("CooptResult", "CooptRun", "CooptData", "Presentation", "IdentifyResult", "IdentifyRun"),
        "tacticli.replay",
    ),
    "IdentifyData": "tacticli.replay",
    **dict.fromkeys(
        (
            "Trials",
            "Table",
            "Beliefs",
            "Ranking",
            "Classification",
            "Evaluations",
            "Replays",
            "Exploration",
        ),
        "tacticli.recipes.steps",
    ),
}


def _record_class(name: str) -> type | None:
    module = _RECORDS.get(name)
    if module is None:
        return None
    cls = getattr(importlib.import_module(module), name, None)  # a fixed table, not the entry
    return cls if isinstance(cls, type) else None


def _name_of(obj: Any) -> str | None:
    name = type(obj).__name__
    return name if _record_class(name) is type(obj) else None


class _Encoder:
    def __init__(self) -> None:
        self.arrays: dict[str, np.ndarray] = {}

    def array(self, a: np.ndarray) -> dict[str, Any]:
        key = f"a{len(self.arrays)}"
        if a.dtype == object:
            if not all(isinstance(v, str) for v in a.flat):
                raise Uncacheable("an object array that is not all strings")
            self.arrays[key] = a.astype(str) if a.size else np.zeros(a.shape, dtype="U1")
            return {"__array": key, "strings": True}
        if a.dtype.hasobject or a.dtype.kind not in "biufcUSM":
            raise Uncacheable(f"an array of dtype {a.dtype}")
        self.arrays[key] = a
        return {"__array": key}

    def __call__(self, obj: Any) -> Any:
        if obj is None or isinstance(obj, bool | str):
            return obj
        if isinstance(obj, int | np.integer):
            return int(obj)
        if isinstance(obj, float | np.floating):
            return float(obj)
        if isinstance(obj, np.ndarray):
            return self.array(obj)
        if isinstance(obj, tuple):
            return {"__tuple": [self(v) for v in obj]}
        if isinstance(obj, list):
            return [self(v) for v in obj]
        if isinstance(obj, Mapping):
            return {"__items": [[self(k), self(v)] for k, v in obj.items()]}
        name = _name_of(obj)
        if name == "PairBeliefs":
            return {"__beliefs": self(obj.to_dict())}
        if name is not None and dataclasses.is_dataclass(obj):
            fields = dataclasses.fields(obj)
            if any(not f.init for f in fields):
                raise Uncacheable(f"{name} has fields set after construction")
            return {
                "__record": name,
                "fields": {f.name: self(getattr(obj, f.name)) for f in fields},
            }
        raise Uncacheable(f"a {type(obj).__name__}")


class _Decoder:
    def __init__(self, arrays: Mapping[str, np.ndarray]) -> None:
        self.arrays = arrays
        self.classes: dict[str, type | None] = {}

    def cls(self, name: str) -> type:
        if name not in self.classes:
            self.classes[name] = _record_class(name)
        cls = self.classes[name]
        if cls is None:
            raise ValueError(f"unknown record {name!r}")
        return cls

    def __call__(self, obj: Any) -> Any:
        if isinstance(obj, list):
            return [self(v) for v in obj]
        if not isinstance(obj, dict):
            return obj
        if "__array" in obj:
            a = self.arrays[str(obj["__array"])]
            return a.astype(object) if obj.get("strings") else a
        if "__tuple" in obj:
            return tuple(self(v) for v in obj["__tuple"])
        if "__items" in obj:
            return {_hashable(self(k)): self(v) for k, v in obj["__items"]}
        if "__beliefs" in obj:
            return self.cls("PairBeliefs").from_dict(self(obj["__beliefs"]))  # type: ignore[attr-defined]
        if "__record" in obj:
            cls = self.cls(str(obj["__record"]))
            return cls(**{str(k): self(v) for k, v in dict(obj["fields"]).items()})
        raise ValueError("unknown node")


def _hashable(v: Any) -> Any:
    return tuple(_hashable(x) for x in v) if isinstance(v, list | tuple) else v


# ------------------------------------------------------------------------------------ entries


def _paths(folder: Path, step: Step, key: str) -> tuple[Path, Path]:
    base = folder / f"{step.id}-{key}"
    return base.with_name(base.name + ".npz"), base.with_name(base.name + ".sha256")


def save(
    output: Path,
    folder: Path,
    step: Step,
    key: str,
    result: Any,
    summary: Any,
    files: Iterable[str],
) -> str | None:
    """Write the entry; returns why it could not be cached, or None."""
    enc = _Encoder()
    try:
        tree = enc(result)
    except Uncacheable as exc:
        return f"not cached: the result holds {exc}"
    recorded = [{"path": f, "sha256": file_digest(inside(output, f))} for f in dict.fromkeys(files)]
    meta = {
        "format": FORMAT,
        "step": step.id,
        "key": key,
        "summary": summary,
        "files": recorded,
        "result": tree,
    }
    buf = io.BytesIO()
    blob = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    np.savez(buf, **{_META: blob}, **enc.arrays)
    data = buf.getvalue()
    npz, sha = _paths(folder, step, key)
    write_atomic(npz, lambda fh: fh.write(data), binary=True)
    digest = hashlib.sha256(data).hexdigest()
    write_atomic(sha, lambda fh: fh.write(digest + "\n"), binary=False)
    return None


def probe(output: Path, folder: Path, step: Step, key: str) -> str:
    """Why the step would run ("" if the cache would serve it), reading no result."""
    return load(output, folder, step, key, decode=False)[1]


def load(
    output: Path, folder: Path, step: Step, key: str, decode: bool = True
) -> tuple[Hit | None, str]:
    """``(hit, "")`` from a valid entry, else ``(None, why the step must run)``."""
    npz, sha = _paths(folder, step, key)
    if not npz.exists() or not sha.exists():
        return None, "not in the cache"
    try:
        want = sha.read_text(encoding="ascii").strip()
        data = npz.read_bytes()
    except (OSError, UnicodeDecodeError):
        return None, "cache entry unreadable"
    if not _HEX64.fullmatch(want) or hashlib.sha256(data).hexdigest() != want:
        return None, "cache entry damaged"
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(arrays.pop(_META).tobytes().decode())
        if meta.get("format") != FORMAT or meta.get("key") != key or meta.get("step") != step.id:
            return None, "cache entry of another step"
        files = [str(f["path"]) for f in meta["files"]]
        for f in meta["files"]:
            why = _changed(output, str(f["path"]), str(f["sha256"]))
            if why:
                return None, why
        result = _Decoder(arrays)(meta["result"]) if decode else None
    except (ValueError, KeyError, TypeError, OSError, TacticliError) as exc:
        return None, f"cache entry unusable ({type(exc).__name__})"
    return Hit(result, meta["summary"], files), ""


def _changed(output: Path, name: str, sha256: str) -> str | None:
    """Why the recorded output ``name`` cannot be trusted any more (None if it can)."""
    if output_problem(name):
        return f"{name}: not a file of this output folder"
    p = inside(output, name)
    if not p.is_file():
        return f"{name} is missing"
    if file_digest(p) != sha256:
        return f"{name} changed"
    return None
