"""``tacticli encode {pca,biotac,lda,standard}``: trials (or a features table) -> features table."""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from tacticli.cli._common import (
    FiniteFloatRange,
    OutputFile,
    echo_json,
    echo_table,
    json_option,
    progress,
)
from tacticli.cli.viz import VizTarget, viz_options
from tacticli.errors import InputError

if TYPE_CHECKING:
    from tacticli.features import FeatureTable

# The library (numpy, tacticli.features, the encoders) is imported inside the commands, so that
# `tacticli encode pca --help` (and every command importing these helpers) starts in a tenth of
# a second (benchmarks/run_all.py, target 6).

TABLE_SUFFIXES = (".parquet", ".csv")


def is_table(path: str) -> bool:
    return Path(path).suffix.lower() in TABLE_SUFFIXES


def load_input(path: str, filters: dict[str, Any], label: str = "reading") -> FeatureTable | list:
    """A features table (by extension) or the trials of an MCAP file / folder, with a bar."""
    if is_table(path):
        import numpy as np

        from tacticli.features import read_table

        table = read_table(path)
        for col, key in (
            ("object", "objects"),
            ("movement", "movements"),
            ("morphology", "morphologies"),
            ("session", "sessions"),
        ):
            if filters.get(key):
                table = table.subset(np.isin(getattr(table, col), list(filters[key])))
        if not len(table):
            raise InputError("no rows match (check the filters)", path=path)
        return table
    from tacticli.store import dataset_files
    from tacticli.store.cache import read_cached

    files = dataset_files(path)
    with progress(None, length=len(files), label=f"{label} {len(files)} file(s)") as bar:
        trials = read_cached(
            path, on_file=lambda _f: bar.update(1), **{k: v or None for k, v in filters.items()}
        )
    if not trials:
        raise InputError("no trials match (check the filters)", path=path)
    return trials


def filter_options(f: Callable) -> Callable:
    for name, dest in (
        ("session", "sessions"),
        ("morphology", "morphologies"),
        ("movement", "movements"),
        ("object", "objects"),
    ):
        f = click.option(
            f"--{name}", dest, multiple=True, help=f"Only trials of this {name} (repeatable)."
        )(f)
    return f


# the options of every encode command that say what to read and write, not how to encode
_NOT_ENCODER = {"source", "output", "using", "as_json", "rrd", "spawn", "connect"} | {
    "sessions",
    "morphologies",
    "movements",
    "objects",
}


def _refuse_encoder_options_with_using(f: Callable) -> Callable:
    """``--using`` applies a saved encoder as it was fitted: an encoder option given beside it
    would be ignored, so it is a one-line error naming them (the defaults are not given)."""

    @functools.wraps(f)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        if kwargs.get("using") is not None:
            from click.core import ParameterSource

            ctx = click.get_current_context()
            given = [
                max(p.opts, key=len)
                for p in ctx.command.params
                if p.name not in _NOT_ENCODER
                and ctx.get_parameter_source(p.name or "") not in (ParameterSource.DEFAULT, None)
            ]
            if given:
                raise InputError(
                    f"the saved encoder is applied as it was fitted, so {', '.join(given)} "
                    "would be ignored; drop them, or fit a new encoder without --using",
                    path=kwargs["using"],
                    field="--using",
                )
        return f(*args, **kwargs)

    return wrapper


def common_options(f: Callable) -> Callable:
    f = viz_options(f)
    f = json_option(f)
    f = click.option(
        "--using",
        type=click.Path(exists=True, dir_okay=False),
        help="Apply the encoder saved with this features table instead of fitting a new one "
        "(as it was fitted: no encoder option goes with it).",
    )(f)
    f = click.option(
        "-o",
        "--output",
        required=True,
        type=OutputFile(suffixes=(".parquet", ".csv")),
        help="Features table to write (.parquet or .csv).",
    )(f)
    f = filter_options(f)
    f = _refuse_encoder_options_with_using(f)
    return click.argument("source", type=click.Path(exists=True))(f)


def make_encoder(method: str, **options: Any) -> Any:
    """:func:`tacticli.encode.make_encoder`, imported on use: scikit-learn takes a second to
    import and `fit`, `rank` and `--help` never need it."""
    from tacticli.encode import make_encoder as make

    return make(method, **options)


def saved_encoder(table_path: str) -> Any:
    """The fitted encoder saved with a features table."""
    from tacticli.features import read_table

    saved = read_table(table_path).encoder
    if not saved:
        raise InputError(
            "this table carries no saved encoder", path=table_path, field="tacticli.encoder"
        )
    from tacticli.encode import encoder_from_dict

    return encoder_from_dict(saved)


def encode_with(encoder: Any, data: FeatureTable | list, *, fit: bool) -> FeatureTable:
    """Encode trials (or re-encode a table), fitting the encoder first when ``fit``."""
    from tacticli.features import FeatureTable

    if encoder.kind == "biotac" and not isinstance(data, FeatureTable):
        if fit:
            encoder.fit(data)
        with progress(None, length=len(data), label="encoding") as bar:
            return encoder.transform(data, progress=bar.update)
    return encoder.fit_transform(data) if fit else encoder.transform(data)


def run(
    encoder: Any,
    source: str,
    output: str,
    using: str | None,
    filters: dict[str, Any],
    as_json: bool,
    viz: VizTarget | None = None,
) -> None:
    from tacticli.features import write_table

    data = load_input(source, filters)
    if using is not None:
        encoder = saved_encoder(using)
        table = encode_with(encoder, data, fit=False)
    elif encoder is None:
        raise InputError("give an encoder or --using")
    else:
        table = encode_with(encoder, data, fit=True)
    write_table(table, output)
    if viz:
        task = getattr(encoder, "task", None)
        viz.log("encode", "tacticli.viz.beliefs:log_encoding", table, task)
    rows = []
    maps = getattr(encoder, "maps_", {})
    for p in table.pairs:
        info = maps[p].info if p in maps else {}
        evr = info.get("explained_variance_ratio")
        rows.append(
            {
                "pair": p,
                "trials": int(table.rows(p).sum()),
                "dims": table.n_features(p),
                "features": ",".join(table.names_for(p)),
                **({"explained_var": float(sum(evr))} if evr is not None else {}),
            }
        )
    if as_json:
        echo_json(
            {
                "output": output,
                "encoder": encoder.kind,
                "applied_saved_encoder": using,
                "trials": len(table),
                "tasks": table.tasks,
                "pairs": rows,
            }
        )
        return
    echo_table(rows)
    click.echo(
        f"{len(table)} trials, {len(rows)} pairs -> {output} "
        f"({encoder.kind}{', saved encoder from ' + using if using else ''})"
    )


MAX_FRAMES = 10_000  # frames per trial and channel after alignment: beyond it PCA needs GBs


def _check_length(ctx: Any, param: Any, value: str) -> str:
    if value in ("truncate", "resample"):
        return value
    try:
        n = int(value)
    except ValueError:
        raise click.BadParameter(
            f"expected truncate, resample or a number of frames, got {value!r}"
        ) from None
    if not 1 <= n <= MAX_FRAMES:
        raise click.BadParameter(f"{n} is not in the range 1<=x<={MAX_FRAMES}")
    return value


def frame_options(f: Callable) -> Callable:
    """``--baseline`` and ``--length``: how a trial's frames become one vector (pca, lda,
    standard)."""
    f = click.option(
        "--length",
        default="truncate",
        show_default=True,
        callback=_check_length,
        help="Common trial length per pair: truncate (to the shortest), resample (to the "
        f"median), or N frames (1 <= N <= {MAX_FRAMES}).",
    )(f)
    return click.option(
        "--baseline",
        type=click.Choice(["first", "none"]),
        default="first",
        show_default=True,
        help="Subtract each trial's first frame (Scimeca eq. 1) or keep frames as recorded.",
    )(f)


def _filters(kw: dict[str, Any]) -> dict[str, Any]:
    return {k: kw.pop(k) for k in ("objects", "movements", "morphologies", "sessions")}


@click.group("encode")
def encode_group() -> None:
    """Encode trials into a features table, one encoder per (movement, morphology) pair.

    \b
    tacticli encode pca scimeca-exp1.mcap -o scimeca.features.parquet --components 2
    tacticli encode biotac phac2-hold.mcap -o phac.features.parquet
    tacticli encode pca new.mcap -o new.features.parquet --using scimeca.features.parquet
    """


@encode_group.command("pca")
@common_options
@click.option(
    "--components", default=2, show_default=True, help="Principal components kept per pair."
)
@frame_options
def pca(
    source: str,
    output: str,
    using: str | None,
    as_json: bool,
    components: int,
    baseline: str,
    length: str,
    **kw: Any,
) -> None:
    """Per-pair PCA of baseline-subtracted, min-max scaled frames (Scimeca eq. 1-4).

    \b
    tacticli encode pca scimeca-exp1.mcap -o scimeca.features.parquet --components 2
    """
    filters = _filters(kw)
    run(
        make_encoder("pca", components=components, baseline=baseline, length=length),
        source,
        output,
        using,
        filters,
        as_json,
        viz=kw.pop("viz"),
    )


@encode_group.command("lda")
@common_options
@click.option(
    "--task", help="Task whose classes the projection separates (required unless --using)."
)
@click.option(
    "--components",
    type=click.IntRange(1),
    default=None,
    help="Discriminant directions kept (default K-1).",
)
@frame_options
def lda(
    source: str,
    output: str,
    using: str | None,
    as_json: bool,
    task: str | None,
    components: int | None,
    baseline: str,
    length: str,
    **kw: Any,
) -> None:
    """Per-pair linear discriminant analysis, supervised by a task's labels.

    SOURCE is trials (MCAP file or folder) or a features table (its columns are projected).

    \b
    tacticli encode lda scimeca-exp1.mcap -o texture.lda.parquet --task texture
    """
    filters = _filters(kw)
    if task is None and using is None:
        raise InputError("lda is supervised: give --task", field="--task")
    run(
        make_encoder("lda", task=task, components=components, baseline=baseline, length=length),
        source,
        output,
        using,
        filters,
        as_json,
        viz=kw.pop("viz"),
    )


@encode_group.command("standard")
@common_options
@frame_options
def standard(
    source: str,
    output: str,
    using: str | None,
    as_json: bool,
    baseline: str,
    length: str,
    **kw: Any,
) -> None:
    """Per-pair z-scores (training mean and standard deviation).

    \b
    tacticli encode standard xu.features.parquet -o xu.z.parquet
    """
    filters = _filters(kw)
    run(
        make_encoder("standard", baseline=baseline, length=length),
        source,
        output,
        using,
        filters,
        as_json,
        viz=kw.pop("viz"),
    )


class _BioTacHelp(click.Command):
    """``encode biotac --help`` ends with every feature's name and meaning (imported only when
    help is shown: the encoders pull in scipy and scikit-learn)."""

    def format_epilog(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        from tacticli.encode.biotac import FEATURES, RICH

        with formatter.section("Features (--features name,name,... or rich)"):
            formatter.write_dl(list(FEATURES.items()))
        formatter.write_paragraph()
        formatter.write_text(
            "rich = " + ", ".join(RICH) + ", plus compliance and traction where every trial of "
            "the pair has a displacement / force stream. Every value is finite, or the trial is "
            "refused with an error naming it and the reason."
        )


@encode_group.command("biotac", cls=_BioTacHelp)
@common_options
@click.option(
    "--features",
    help="Comma-separated features for every pair, or 'rich' (every descriptor; see below). "
    "Default: compliance for press, texture for slide, thermal for static, compliance+thermal "
    "for hold.",
)
@click.option(
    "--electrodes",
    default="18",
    show_default=True,
    help="Electrodes for compliance (1-based, comma-separated) or 'all'.",
)
@click.option(
    "--onset",
    type=click.Choice(["auto", "pdc", "start"]),
    default=None,
    help="Contact onset: PDC threshold crossing (pdc), that or the first frame (auto), or the "
    "first frame (start). Default: start for hold, auto otherwise.",
)
@click.option(
    "--onset-threshold",
    type=FiniteFloatRange(),
    default=10.0,
    show_default=True,
    help="PDC rise above baseline that marks contact, ADC counts.",
)
@click.option(
    "--compliance-s",
    type=FiniteFloatRange(min=0),
    default=4.0,
    show_default=True,
    help="Compliance read-out, seconds after onset.",
)
@click.option(
    "--thermal-s",
    type=FiniteFloatRange(min=0),
    default=15.0,
    show_default=True,
    help="Thermal read-out, seconds after onset (clipped to the trial's end).",
)
@click.option(
    "--avg-s",
    type=FiniteFloatRange(min=0),
    default=0.5,
    show_default=True,
    help="Averaging window before each read-out, seconds.",
)
@click.option(
    "--fingers", default="mean", show_default=True, help="mean, each, or one finger (F0)."
)
def biotac(
    source: str,
    output: str,
    using: str | None,
    as_json: bool,
    features: str | None,
    electrodes: str,
    onset: str | None,
    onset_threshold: float,
    compliance_s: float,
    thermal_s: float,
    avg_s: float,
    fingers: str,
    **kw: Any,
) -> None:
    """BioTac compliance, texture and thermal features (Xu et al. 2013 eq. 1-3) and richer ones.

    \b
    tacticli encode biotac biotac-sim.mcap -o xu.features.parquet
    tacticli encode biotac phac2-hold.mcap -o phac.parquet --features compliance,tdc_delta
    tacticli encode biotac slides.mcap --features rich -o slides.features.parquet
    """
    filters = _filters(kw)
    enc = make_encoder(
        "biotac",
        features=features,
        electrodes=electrodes,
        onset=onset,
        onset_threshold=onset_threshold,
        compliance_s=compliance_s,
        thermal_s=thermal_s,
        avg_s=avg_s,
        fingers=fingers,
    )
    run(enc, source, output, using, filters, as_json, viz=kw.pop("viz"))
