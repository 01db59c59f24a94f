"""The step cache: what a step's key is made of, and its entries in ``<output>/.cache``."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from tacticli import __version__
from tacticli.recipes.spec import RunContext, Step, resolve_path


def _fingerprint_input(value: Any, base: Path) -> str:
    p = resolve_path(str(value), base)
    if p.is_file():
        st = p.stat()
        return f"{p}:{st.st_size}:{st.st_mtime_ns}"
    if p.is_dir():
        parts = sorted(
            f"{f}:{f.stat().st_size}:{f.stat().st_mtime_ns}" for f in p.rglob("*") if f.is_file()
        )
        return hashlib.sha256("\n".join(parts).encode()).hexdigest()
    return str(value)


def step_key(ctx: RunContext, step: Step) -> str:
    """Hash of the step's kind, parameters, inputs (earlier keys or file stamps) and version."""
    base = Path(ctx.recipe.path).parent
    ins = {}
    for name, value in sorted(step.params.items()):
        if isinstance(value, str) and value in ctx.keys:
            ins[name] = ctx.keys[value]
        elif name in ("input", "inputs", "path", "using", "objects", "beliefs") and isinstance(
            value, str
        ):
            ins[name] = _fingerprint_input(value, base)
    blob = json.dumps(
        {"v": __version__, "kind": step.kind, "params": step.params, "inputs": ins},
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:20]
