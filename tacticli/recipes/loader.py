"""Parsing and validating a recipe: every problem at once, each with file:line:column."""

from __future__ import annotations

import hashlib
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from tacticli.choices import density_conflict
from tacticli.errors import InputError, RecipeError
from tacticli.recipes import steps as _steps  # noqa: F401 - registers the step kinds
from tacticli.recipes.spec import (
    STEP_KINDS,
    Mark,
    Option,
    Recipe,
    Step,
    id_problem,
    output_problem,
    resolve_path,
)
from tacticli.yamlfile import YamlError, compose, construct, loads, read_text

_TOP_KEYS = {"name": "str", "output": "path", "rrd": "path", "steps": "list", "description": "str"}


def _mark(node: yaml.Node, file: str) -> Mark:
    return Mark(file, node.start_mark.line + 1, node.start_mark.column + 1)


class _Errors:
    def __init__(self) -> None:
        self.items: list[str] = []

    def add(self, mark: Mark, where: str, msg: str) -> None:
        self.items.append(f"{mark}: {where}: {msg}")

    def raise_if_any(self) -> None:
        if self.items:
            n = len(self.items)
            head = f"{n} problem{'s' if n > 1 else ''} in recipe"
            raise RecipeError(head + ":\n  " + "\n  ".join(self.items))


def _check_type(value: Any, opt: Option) -> str | None:
    """None if ``value`` fits ``opt``, else what was expected."""
    t = opt.type
    ok: bool
    if value is None:
        return None if not opt.required else "a value"
    if t == "int":
        ok = isinstance(value, int) and not isinstance(value, bool)
        want = "an integer"
    elif t == "float":
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        want = "a number"
    elif t == "bool":
        ok = isinstance(value, bool)
        want = "true or false"
    elif t in ("str", "path", "step", "step|path"):
        ok = isinstance(value, str) and bool(value)
        if opt.pattern is not None and isinstance(value, int) and not isinstance(value, bool):
            ok = True  # e.g. `electrodes: 18`, which YAML reads as a number
        want = "a non-empty string"
    elif t == "list[str]":
        ok = isinstance(value, list) and all(isinstance(v, str | int | float) for v in value)
        want = "a list of names"
    elif t == "list[float]":
        ok = isinstance(value, list) and all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in value
        )
        want = "a list of numbers"
    elif t == "mapping":
        ok = isinstance(value, dict)
        want = "a mapping"
    else:
        raise AssertionError(f"unknown option type {t}")
    if not ok:
        return f"expected {want}, got {value!r}"
    if opt.pattern is not None and not re.fullmatch(opt.pattern, str(value)):
        return f"expected {opt.help or opt.pattern}, got {value!r}"
    if opt.choices is not None:
        vals = value if isinstance(value, list) else [value]
        bad = [v for v in vals if v not in opt.choices]
        if bad:
            return f"expected one of {', '.join(map(str, opt.choices))}, got {bad[0]!r}"
    if opt.min is not None or opt.max is not None:
        vals = value if isinstance(value, list) else [value]
        for v in vals:
            if isinstance(v, int | float) and (
                (opt.min is not None and v < opt.min) or (opt.max is not None and v > opt.max)
            ):
                lo = None if opt.min is None else f"{opt.min:g}"
                hi = None if opt.max is None else f"{opt.max:g}"
                rng = f"in [{lo}, {hi}]" if lo and hi else (f">= {lo}" if lo else f"<= {hi}")
                return f"expected a value {rng}, got {v!r}"
    return None


def _coerce_set(raw: str) -> Any:
    """``--set`` values are YAML scalars: ``3`` is an int, ``[a, b]`` a list, ``x`` a string."""
    try:
        return loads(raw, "--set")
    except YamlError:
        return raw


def load_recipe(
    path: str | os.PathLike[str],
    overrides: Sequence[str] = (),
    output: str | os.PathLike[str] | None = None,
) -> Recipe:
    """Parse and validate a recipe; every problem is reported at once, with file:line:column."""
    p = Path(path)
    file = str(path)
    try:
        text = read_text(p, "recipe")
        root = compose(text, file)
    except YamlError as exc:
        raise RecipeError(str(exc)) from None
    except InputError as exc:
        raise RecipeError(str(exc)) from None
    errors = _Errors()
    top = Mark(file, 1, 1)
    if not isinstance(root, yaml.MappingNode):
        raise RecipeError(
            f"{top}: recipe: expected a mapping with 'steps', got {type(root).__name__}"
        )
    fields: dict[str, tuple[yaml.Node, yaml.Node]] = {}
    for k, v in root.value:
        key = str(k.value)
        if key not in _TOP_KEYS:
            errors.add(
                _mark(k, file), key, f"unknown key; expected one of {', '.join(sorted(_TOP_KEYS))}"
            )
        fields[key] = (k, v)
    if "steps" not in fields:
        errors.add(top, "steps", "missing; a recipe needs a list of steps")
        errors.raise_if_any()
    steps_node = fields["steps"][1]
    if not isinstance(steps_node, yaml.SequenceNode) or not steps_node.value:
        errors.add(_mark(steps_node, file), "steps", "expected a non-empty list of steps")
        errors.raise_if_any()

    steps: list[Step] = []
    seen: dict[str, Mark] = {}
    for i, node in enumerate(steps_node.value):
        where = f"steps[{i}]"
        if not isinstance(node, yaml.MappingNode) or len(node.value) != 1:
            errors.add(
                _mark(node, file),
                where,
                "expected one command name mapping to its options, e.g. '- encode: {method: pca}'",
            )
            continue
        knode, vnode = node.value[0]
        kind = str(knode.value)
        if kind not in STEP_KINDS:
            errors.add(
                _mark(knode, file),
                where,
                f"unknown step {kind!r}; expected one of {', '.join(sorted(STEP_KINDS))}",
            )
            continue
        if vnode.tag == "tag:yaml.org,2002:null":
            params, marks = {}, {}
        elif not isinstance(vnode, yaml.MappingNode):
            errors.add(_mark(vnode, file), f"{where}.{kind}", "expected a mapping of options")
            continue
        else:
            params = {str(k.value): construct(v) for k, v in vnode.value}
            marks = {str(k.value): _mark(v, file) for k, v in vnode.value}
        sid = str(params.pop("id", kind))
        if "id" in marks and (bad := id_problem(sid)):
            errors.add(marks["id"], f"{where}.{kind}.id", bad)
        if sid in seen:
            errors.add(
                _mark(knode, file),
                where,
                f"duplicate step id {sid!r} (first at {seen[sid]}); give one of them an 'id'",
            )
        seen[sid] = _mark(knode, file)
        steps.append(Step(sid, kind, params, _mark(knode, file), marks, i))

    # --set step.option=value
    by_id = {s.id: s for s in steps}
    for ov in overrides:
        key, eq, raw = ov.partition("=")
        sid, dot, opt = key.partition(".")
        if not eq or not dot or not opt:
            errors.add(Mark("--set", 1, 1), ov, "expected step.option=value, e.g. replay.seeds=100")
            continue
        if sid not in by_id:
            errors.add(
                Mark("--set", 1, 1), ov, f"no step {sid!r}; steps are {', '.join(by_id) or '-'}"
            )
            continue
        s = by_id[sid]
        by_id[sid] = Step(
            s.id,
            s.kind,
            {**s.params, opt: _coerce_set(raw)},
            s.mark,
            {**s.marks, opt: Mark("--set", 1, 1)},
            s.index,
        )
    steps = [by_id[s.id] for s in steps]

    # options, types, references
    earlier: set[str] = set()
    written: dict[str, str] = {}
    for i, s0 in enumerate(steps):
        kind = STEP_KINDS[s0.kind]
        opts = kind.options_for(s0.params)
        # a misspelt variant (rig: cyskn) is its own error; it must not make the options of
        # the meant variant look unknown too
        lenient = {
            o
            for key, table in kind.variants.items()
            if str(s0.params.get(key, kind.options[key].default)) not in table
            for variant in table.values()
            for o in variant
        }
        # like a repeatable CLI option, a list option takes a single value too
        params = {
            k: [v]
            if k in opts
            and opts[k].type.startswith("list")
            and not isinstance(v, list)
            and v is not None
            else v
            for k, v in s0.params.items()
        }
        s = steps[i] = Step(s0.id, s0.kind, params, s0.mark, s0.marks, s0.index)
        where = f"steps[{s.index}].{s.kind}"
        for name, value in s.params.items():
            mark = s.marks.get(name, s.mark)
            if name not in opts:
                if name in lenient:
                    continue
                errors.add(
                    mark,
                    f"{where}.{name}",
                    f"unknown option; expected one of {', '.join(sorted(opts))}",
                )
                continue
            problem = _check_type(value, opts[name])
            if problem:
                errors.add(mark, f"{where}.{name}", problem)
                continue
            o = opts[name]
            if o.writes and (bad := output_problem(str(value))):
                errors.add(mark, f"{where}.{name}", bad)
                continue
            if o.writes:
                # two steps writing one file would each find it changed and rerun forever
                key = os.path.normpath(str(value))
                if key in written:
                    errors.add(
                        mark, f"{where}.{name}", f"{value!r} is also written by {written[key]}"
                    )
                    continue
                written[key] = f"step {s.id!r} ({mark})"
            if o.type in ("step", "step|path") and isinstance(value, str):
                if value in earlier:
                    continue
                if o.type == "step":
                    errors.add(
                        mark, f"{where}.{name}", f"expected an earlier step id, got {value!r}"
                    )
                elif not resolve_path(value, p.parent).exists():
                    errors.add(
                        mark,
                        f"{where}.{name}",
                        f"expected an earlier step id or an existing file, got {value!r}",
                    )
        for name, o in opts.items():
            if o.required and s.params.get(name) is None:
                errors.add(s.mark, f"{where}.{name}", "missing required option")
        if "density" in opts and "covariance" in opts and s.params.get("density") is not None:
            cov = s.params.get("covariance", opts["covariance"].default)
            if why := density_conflict(str(cov), str(s.params["density"])):
                errors.add(s.marks.get("density", s.mark), f"{where}.density", why)
        earlier.add(s.id)

    def top_value(key: str) -> Any:
        return construct(fields[key][1]) if key in fields else None

    for key in ("name", "output", "rrd", "description"):
        value = top_value(key)
        if key not in fields or value is None:
            continue
        mark = _mark(fields[key][1], file)
        if not isinstance(value, str) or not value:
            errors.add(mark, key, f"expected a non-empty string, got {value!r}")
        elif key == "rrd" and (bad := output_problem(value)):
            errors.add(mark, key, bad)
    errors.raise_if_any()

    name = str(top_value("name") or p.stem)
    out = Path(output) if output is not None else Path(top_value("output") or f"out/{name}")
    digest = hashlib.sha256((text + "\n" + "\n".join(overrides)).encode()).hexdigest()[:16]
    return Recipe(
        path=file,
        name=name,
        output=out,
        rrd=top_value("rrd"),
        steps=tuple(steps),
        hash=digest,
        text=text,
    )
