"""YAML recipes: a whole study in one file (issue 7).

A recipe names its steps after CLI commands, with the CLI's option names::

    name: quickstart
    output: out/quickstart            # one folder for everything the recipe writes
    rrd: quickstart.rrd               # optional: every step logs into this recording
    steps:
      - acquire: {rig: cyskin, repeats: 3, seed: 0}
      - encode: {method: pca, input: acquire, components: 2}
      - fit: {input: encode, task: texture}
      - rank: {input: fit}

A step's ``id`` defaults to its command name (``acquire``); ``input`` names an earlier step (results
pass in memory) or a file. Everything is validated before anything runs, with file:line:column
marks; ``--set step.option=value`` overrides; a step whose inputs, parameters and code version are
unchanged is served from the output folder's cache. The step kinds live in
``tacticli.pipeline``; this module is only the recipe language and its runner.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import re
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from tacticli import __version__
from tacticli.errors import RecipeError
from tacticli.fileio import write_atomic
from tacticli.tables import format_table

# ---------------------------------------------------------------------------------------- specs


@dataclass(frozen=True)
class Option:
    """One step option: its type (``int``, ``float``, ``str``, ``bool``, ``list[str]``, ``path``,
    ``step``, ``step|path``, ``mapping``), default, and constraints."""

    type: str
    default: Any = None
    required: bool = False
    choices: tuple[Any, ...] | None = None
    min: float | None = None
    max: float | None = None
    help: str = ""
    pattern: str | None = None  # a str (or int) option's whole value must match this regex


@dataclass(frozen=True)
class StepKind:
    """A step kind named after a CLI command; ``run(ctx, step)`` returns the step's result."""

    name: str
    options: Mapping[str, Option]
    run: Callable[[RunContext, Step], Any]
    help: str = ""
    # logs a (possibly cached) result into the recipe's recording: ``log(ctx, step, result)``
    log: Callable[[RunContext, Step, Any], None] | None = None
    # a choice option whose value selects extra options, e.g. encode.method -> pca/biotac
    variants: Mapping[str, Mapping[str, Mapping[str, Option]]] = field(default_factory=dict)

    def options_for(self, params: Mapping[str, Any]) -> dict[str, Option]:
        opts = dict(self.options)
        for key, table in self.variants.items():
            extra = table.get(str(params.get(key, self.options[key].default)), {})
            opts.update(extra)
        return opts


STEP_KINDS: dict[str, StepKind] = {}


def step_kind(kind: StepKind) -> StepKind:
    STEP_KINDS[kind.name] = kind
    return kind


# ------------------------------------------------------------------------------------ recipes


@dataclass(frozen=True)
class Mark:
    file: str
    line: int
    column: int

    def __str__(self) -> str:
        return f"{self.file}:{self.line}:{self.column}"


@dataclass(frozen=True)
class Step:
    id: str
    kind: str
    params: Mapping[str, Any]
    mark: Mark
    marks: Mapping[str, Mark] = field(default_factory=dict)
    index: int = 0  # position in the recipe's list of steps


@dataclass(frozen=True)
class Recipe:
    path: str
    name: str
    output: Path
    rrd: str | None
    steps: tuple[Step, ...]
    hash: str
    text: str


_TOP_KEYS = {"name": "str", "output": "path", "rrd": "path", "steps": "list", "description": "str"}


def _mark(node: yaml.Node, file: str) -> Mark:
    return Mark(file, node.start_mark.line + 1, node.start_mark.column + 1)


def _plain(node: yaml.Node) -> Any:
    """The Python value of a composed node (built directly: re-serialising a lone empty
    scalar, as in ``{a: b,c}``, gives text that does not parse back)."""
    if node is None:
        return None
    loader = yaml.SafeLoader("")
    try:
        return loader.construct_document(node)
    finally:
        loader.dispose()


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
        return yaml.safe_load(raw)
    except yaml.YAMLError:
        return raw


def load_recipe(
    path: str | os.PathLike[str],
    overrides: Sequence[str] = (),
    output: str | os.PathLike[str] | None = None,
) -> Recipe:
    """Parse and validate a recipe; every problem is reported at once, with file:line:column."""
    import tacticli.pipeline  # noqa: F401 - registers the step kinds

    p = Path(path)
    file = str(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise RecipeError(f"cannot read recipe: {exc.strerror}", path=p) from exc
    try:
        root = yaml.compose(text)
    except yaml.YAMLError as exc:
        m = getattr(exc, "problem_mark", None)
        where = f"{file}:{m.line + 1}:{m.column + 1}" if m else file
        raise RecipeError(f"{where}: not valid YAML: {getattr(exc, 'problem', exc)}") from None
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
            params = {str(k.value): _plain(v) for k, v in vnode.value}
            marks = {str(k.value): _mark(v, file) for k, v in vnode.value}
        sid = str(params.pop("id", kind))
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
    for i, s0 in enumerate(steps):
        kind = STEP_KINDS[s0.kind]
        opts = kind.options_for(s0.params)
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
            if o.type in ("step", "step|path") and isinstance(value, str):
                if value in earlier:
                    continue
                if o.type == "step":
                    errors.add(
                        mark, f"{where}.{name}", f"expected an earlier step id, got {value!r}"
                    )
                elif not _resolve_path(value, p.parent).exists():
                    errors.add(
                        mark,
                        f"{where}.{name}",
                        f"expected an earlier step id or an existing file, got {value!r}",
                    )
        for name, o in opts.items():
            if o.required and s.params.get(name) is None:
                errors.add(s.mark, f"{where}.{name}", "missing required option")
        earlier.add(s.id)
    errors.raise_if_any()

    def top_value(key: str) -> Any:
        return _plain(fields[key][1]) if key in fields else None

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


def _resolve_path(value: str, base: Path) -> Path:
    """Paths in a recipe are relative to the current folder, then to the recipe's folder;
    ``$TACTICLI_SHARED``-style variables and ``~`` expand."""
    from tacticli.paths import shared_dir

    expanded = os.path.expanduser(value.replace("${shared}", str(shared_dir())))
    expanded = os.path.expandvars(expanded)
    cand = Path(expanded)
    if cand.is_absolute() or cand.exists():
        return cand
    return base / cand


# ------------------------------------------------------------------------------------- running


@dataclass
class StepRecord:
    id: str
    kind: str
    params: dict[str, Any]
    cached: bool
    seconds: float
    summary: dict[str, Any]
    files: list[str]


@dataclass
class RunContext:
    """What a step sees: the recipe, earlier results, the output folder and the shared sink."""

    recipe: Recipe
    results: dict[str, Any] = field(default_factory=dict)
    keys: dict[str, str] = field(default_factory=dict)
    sink: Any = None
    files: list[str] = field(default_factory=list)
    echo: Callable[[str], None] = print

    def input(self, step: Step, name: str = "input") -> Any:
        """An earlier step's result, or a path resolved against the recipe's folder."""
        value = step.params.get(name)
        if value is None:
            raise RecipeError(f"{step.mark}: {step.id}.{name}: missing required option")
        if value in self.results:
            return self.results[value]
        return _resolve_path(str(value), Path(self.recipe.path).parent)

    def out(self, name: str) -> Path:
        """A file in the output folder (recorded in the report)."""
        p = self.recipe.output / name
        p.parent.mkdir(parents=True, exist_ok=True)
        self.files.append(str(p))
        return p

    def params(self, step: Step) -> dict[str, Any]:
        """Every option of the step, defaults filled in."""
        opts = STEP_KINDS[step.kind].options_for(step.params)
        return {k: self.param(step, k) for k in opts}

    def param(self, step: Step, name: str) -> Any:
        kind = STEP_KINDS[step.kind]
        opts = kind.options_for(step.params)
        value = step.params.get(name)
        return opts[name].default if value is None else value


def _fingerprint_input(value: Any, base: Path) -> str:
    p = _resolve_path(str(value), base)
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


def plan(recipe: Recipe) -> list[dict[str, Any]]:
    """What ``--dry-run`` shows: each step with its resolved options."""
    rows = []
    for s in recipe.steps:
        opts = STEP_KINDS[s.kind].options_for(s.params)
        resolved = {k: s.params.get(k, o.default) for k, o in opts.items()}
        rows.append(
            {
                "step": s.id,
                "command": s.kind,
                "options": ", ".join(
                    f"{k}={v}" for k, v in resolved.items() if v is not None and v != []
                ),
            }
        )
    return rows


def run_recipe(
    recipe: Recipe,
    *,
    use_cache: bool = True,
    sink: Any = None,
    echo: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Run every step in order; returns the report (also written as report.json/report.md)."""
    recipe.output.mkdir(parents=True, exist_ok=True)
    (recipe.output / "recipe.yaml").write_text(recipe.text, encoding="utf-8")
    ctx = RunContext(recipe=recipe, sink=sink, echo=echo)
    cache = recipe.output / ".cache"
    cache.mkdir(exist_ok=True)
    records: list[StepRecord] = []
    for s in recipe.steps:
        key = step_key(ctx, s)
        ctx.keys[s.id] = key
        cfile = cache / f"{s.id}-{key}.pkl"
        start = time.perf_counter()
        ctx.files = []
        cached = False
        if use_cache and cfile.exists():
            try:
                with open(cfile, "rb") as fh:
                    result, summary, files = pickle.load(fh)
                cached = all(Path(f).exists() for f in files)
            except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError):
                cached = False
        if not cached:
            result = STEP_KINDS[s.kind].run(ctx, s)
            summary = summarize_result(result)
            files = list(ctx.files)
            entry = (result, summary, files)
            write_atomic(
                cfile,
                lambda fh, e=entry: pickle.dump(e, fh, protocol=pickle.HIGHEST_PROTOCOL),
                binary=True,
            )
        ctx.results[s.id] = result
        kind = STEP_KINDS[s.kind]
        if sink is not None and kind.log is not None:
            kind.log(ctx, s, result)
        rec = StepRecord(
            id=s.id,
            kind=s.kind,
            params=dict(s.params),
            cached=cached,
            seconds=round(time.perf_counter() - start, 3),
            summary=summary,
            files=files,
        )
        records.append(rec)
        echo(
            f"{s.id:<12} {'cached' if cached else 'done':<7} {rec.seconds:7.2f} s  "
            + ", ".join(
                f"{k}={v}"
                for k, v in summary.items()
                if isinstance(v, str | int | float) and not isinstance(v, bool)
            )
        )
    report = {
        "recipe": recipe.path,
        "name": recipe.name,
        "recipe_hash": recipe.hash,
        "tacticli_version": __version__,
        "output": str(recipe.output),
        "rrd": str(recipe.output / recipe.rrd) if recipe.rrd else None,
        "steps": [r.__dict__ for r in records],
    }
    _write_report(recipe, report)
    return report


def summarize_result(result: Any) -> dict[str, Any]:
    """A step result's JSON-safe summary for the report (its ``summary()`` if it has one)."""
    if hasattr(result, "summary") and callable(result.summary):
        return _json_safe(result.summary())
    if isinstance(result, dict):
        return _json_safe({k: v for k, v in result.items() if not k.startswith("_")})
    if isinstance(result, list):
        return {"items": len(result)}
    return {}


def _json_safe(obj: Any) -> Any:
    return json.loads(json.dumps(obj, default=lambda o: getattr(o, "tolist", lambda: str(o))()))


def _write_report(recipe: Recipe, report: dict[str, Any]) -> None:
    (recipe.output / "report.json").write_text(json.dumps(report, indent=2), encoding="utf-8")
    lines = [
        f"# {recipe.name}",
        "",
        f"recipe `{recipe.path}` (hash {recipe.hash}), tacticli {__version__}",
        "",
    ]
    if report.get("rrd"):
        lines += [
            f"Rerun recording: `{report['rrd']}` (open with `tacticli view {report['rrd']}`)",
            "",
        ]
    lines += ["## Steps", "", "```"]
    lines.append(
        format_table(
            [
                {
                    "step": r["id"],
                    "command": r["kind"],
                    "cached": r["cached"],
                    "seconds": r["seconds"],
                }
                for r in report["steps"]
            ]
        )
    )
    lines.append("```")
    for r in report["steps"]:
        tables = r["summary"].get("tables") if isinstance(r["summary"], dict) else None
        if not tables:
            continue
        for title, rows in tables.items():
            lines += ["", f"## {r['id']}: {title}", "", "```", format_table(rows), "```"]
    (recipe.output / "report.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
