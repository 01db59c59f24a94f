"""Encodings, beliefs and rankings (the papers' Fig. 5 and 6, Scimeca's confusion and benefits).

Entities (``<pair>`` is the pair id, e.g. ``a4@3mm``, escaped in the path):

- ``encode/<pair>/points``: Points2D of each trial's first two features, coloured by class
  (class ids and colours from the AnnotationContext on ``encode`` and ``beliefs``).
- ``beliefs/<pair>/ellipses``: LineStrips2D, per class the 1 and 2 sigma ellipses of its
  Gaussian's first two dimensions, from the eigen-decomposition of the covariance (``class_ids``
  say which class a strip is); ``beliefs/<pair>/means``: Points2D of the class means.
  A 1-D pair draws its classes as intervals (mean ± 1 and 2 sigma) on rows y = class index.
- ``beliefs/legend``: the classes' colours and names (points and ellipses share them).
- ``explore/confusion/<pair>/image``: DepthImage (K, K) of the Bhattacharyya confusion Ψ, class
  names on both axes and each cell's value (:func:`tacticli.viz.charts.matrix`).
- ``explore/benefit/...``: each pair's biased benefit as a bar named by its pair, best first
  (:func:`tacticli.viz.charts.hbars`); ``explore/ranking``: the ranking table; ``explore/log``:
  the best pair per iteration (replays).

Without ``iteration`` everything is static (the result of one command); with it, rows sit on
the ``iteration`` timeline so a replay shows beliefs and rankings change (``highlight`` marks the
pair chosen at that iteration with thicker lines).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import rerun as rr

from tacticli.tables import confusion_counts
from tacticli.viz import Sink
from tacticli.viz.blueprints import beliefs_view, entity, evaluate_view, explore_view
from tacticli.viz.calibration import log_reliability
from tacticli.viz.charts import hbars, legend, matrix

if TYPE_CHECKING:
    from tacticli.beliefs import PairBeliefs
    from tacticli.explore import RankedPair
    from tacticli.features import FeatureTable

# Colour-blind-safe qualitative palette (Okabe-Ito), then Tableau for more classes.
PALETTE = np.array(
    [
        [230, 159, 0],
        [86, 180, 233],
        [0, 158, 115],
        [240, 228, 66],
        [0, 114, 178],
        [213, 94, 0],
        [204, 121, 167],
        [148, 103, 189],
        [140, 86, 75],
        [127, 127, 127],
        [188, 189, 34],
        [23, 190, 207],
    ],
    dtype=np.uint8,
)
SIGMAS = (1.0, 2.0)
MAX_BARS = 15  # bars drawn in a ranking or evaluation (the table lists every pair)
MAX_CONFUSION = 2  # confusion matrices logged: the best pairs' (the view shows these)
ELLIPSE_POINTS = 72
ROW_SPACING = 1.0  # 1-D pairs: distance between class rows, in units of the pair's spread


def class_color(k: int) -> np.ndarray:
    return PALETTE[k % len(PALETTE)]


def ellipse(
    mean: Any, cov: Any, n_sigma: float = 1.0, n_points: int = ELLIPSE_POINTS
) -> np.ndarray:
    """(n_points + 1, 2) closed outline of {x : (x-μ)ᵀ Σ⁻¹ (x-μ) = n_sigma²} for a 2-D Gaussian.

    Σ = V diag(w) Vᵀ; the outline is μ + n_sigma · V diag(√w) (cos θ, sin θ), θ evenly spaced,
    so the mean of its first ``n_points`` points is exactly μ.
    """
    mean = np.asarray(mean, dtype=float)
    w, V = np.linalg.eigh(np.asarray(cov, dtype=float))
    theta = np.linspace(0.0, 2.0 * np.pi, n_points, endpoint=False)
    circle = np.stack([np.cos(theta), np.sin(theta)])  # (2, n)
    pts = mean[:, None] + n_sigma * (V * np.sqrt(np.clip(w, 0.0, None))) @ circle
    return np.concatenate([pts.T, pts.T[:1]])


def _context(sink: Sink, classes: Sequence[Any]) -> None:
    key = tuple(str(c) for c in classes)
    if sink.memo.get("classes") == key:  # static: once per recording is enough
        return
    sink.memo["classes"] = key
    ctx = rr.AnnotationContext(
        [
            rr.AnnotationInfo(id=k, label=str(c), color=class_color(k).tolist())
            for k, c in enumerate(classes)
        ]
    )
    for root in ("encode", "beliefs"):
        sink.rec.log(entity(root), ctx, static=True)
    legend(
        sink.rec,
        entity("beliefs", "legend"),
        [str(c) for c in classes],
        [class_color(k).tolist() for k in range(len(classes))],
    )


def _axes(table: FeatureTable | None, pair: str, dims: int) -> tuple[str, ...]:
    """Names of a pair's first two features (the table's, else f0, f1)."""
    names = list((table.feature_names or {}).get(pair, ())) if table is not None else []
    names += [f"f{j}" for j in range(len(names), dims)]
    return tuple(names[: min(dims, 2)]) if dims >= 2 else (names[0], "class (one row each)")


def _add_beliefs_view(sink: Sink, pairs: Sequence[str], dims: dict[str, int]) -> None:
    table = sink.memo.get("table")
    axes = {p: _axes(table, p, d) for p, d in dims.items()}
    sink.memo["axes"] = {**sink.memo.get("axes", {}), **axes}
    n = len(sink.memo.get("classes", ())) or 8
    sink.add_view("beliefs", beliefs_view(list(pairs), axes=sink.memo["axes"], classes=n))


def _at(sink: Sink, iteration: int | None) -> bool:
    """Put the following ``log`` calls on ``iteration`` (True) or make them static (False)."""
    if iteration is None:
        return False
    sink.rec.set_time("iteration", sequence=int(iteration))
    return True


def _spread(X: np.ndarray) -> float:
    s = float(np.nanstd(X)) if X.size else 1.0
    return s if s > 0 and np.isfinite(s) else 1.0


# ---------------------------------------------------------------------- encodings
def log_encoding(
    sink: Sink,
    table: FeatureTable,
    task: str | None = None,
    *,
    pairs: Sequence[str] | None = None,
    classes: Sequence[Any] | None = None,
    iteration: int | None = None,
) -> dict[str, int]:
    """Log each pair's trials as 2-D points coloured by their ``task`` class (by object when
    ``task`` is None); returns rows per pair.

    Unlabelled trials ('' for the task) are left out. ``classes`` fixes the colour order
    (default: sorted labels; pass ``beliefs.classes_`` so points and ellipses agree).
    """
    y_all = table.object if task is None else table.y_for(task)
    classes = (
        list(classes) if classes is not None else sorted({c for c in y_all.tolist() if c != ""})
    )
    index = {str(c): k for k, c in enumerate(classes)}
    _context(sink, classes)
    sink.memo["table"], sink.memo["task"] = table, task
    timed = _at(sink, iteration)
    out: dict[str, int] = {}
    dims: dict[str, int] = {}
    pair_of = table.pair  # (N,) built once: the property makes a new array per call
    labelled = y_all != ""
    for pair in pairs if pairs is not None else sorted(set(pair_of.tolist())):
        mask = (pair_of == pair) & labelled
        if not mask.any():
            continue
        X = table.X[mask]
        X = X[:, ~np.isnan(X).all(axis=0)]  # the pair's own columns (the table pads with NaN)
        ids = np.array([index[str(c)] for c in y_all[mask]], dtype=np.uint16)
        pos = _positions(X, ids, _spread(X[:, :1]))
        sink.rec.log(
            entity("encode", pair, "points"),
            rr.Points2D(pos, class_ids=ids, radii=rr.Radius.ui_points(4.0)),
            static=not timed,
        )
        out[pair] = int(mask.sum())
        dims[pair] = X.shape[1]
    _add_beliefs_view(sink, list(out), dims)
    return out


def _positions(X: np.ndarray, ids: np.ndarray, spread: float) -> np.ndarray:
    if X.shape[1] >= 2:
        return X[:, :2]
    return np.stack([X[:, 0], ids.astype(float) * ROW_SPACING * spread], axis=1)


# ---------------------------------------------------------------------- beliefs
def belief_strips(
    mean: np.ndarray, cov: np.ndarray, spread: float = 1.0
) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """Strips, class ids and sigma levels of one pair: (K, d) means, (K, d, d) covariances."""
    K = mean.shape[0]
    sig = np.asarray(SIGMAS)
    ids = np.repeat(np.arange(K), len(sig)).astype(np.uint16)
    level = np.tile(sig, K)
    if mean.shape[1] >= 2:
        # all classes at once: Σ_k = V_k diag(w_k) V_kᵀ, outline μ_k + s V_k diag(√w_k) (cos, sin)
        w, V = np.linalg.eigh(cov[:, :2, :2])
        theta = np.linspace(0.0, 2.0 * np.pi, ELLIPSE_POINTS, endpoint=False)
        theta = np.append(theta, 0.0)  # closed
        circle = np.stack([np.cos(theta), np.sin(theta)])  # (2, n + 1)
        A = V * np.sqrt(np.clip(w, 0.0, None))[:, None, :]  # (K, 2, 2)
        pts = mean[:, None, :2, None] + sig[None, :, None, None] * (A[:, None] @ circle)
        strips = list(np.swapaxes(pts, -1, -2).reshape(K * len(sig), -1, 2))
    else:
        sd = np.sqrt(cov[:, 0, 0])
        y = np.arange(K) * ROW_SPACING * spread
        strips = [
            np.array([[mean[k, 0] - s * sd[k], y[k]], [mean[k, 0] + s * sd[k], y[k]]])
            for k, s in zip(ids, level, strict=True)
        ]
    return strips, ids, level


def log_beliefs(
    sink: Sink,
    beliefs: PairBeliefs,
    *,
    pairs: Sequence[str] | None = None,
    iteration: int | None = None,
    highlight: str | None = None,
) -> list[str]:
    """Log every pair's class Gaussians as 1 and 2 sigma ellipses plus their means.

    Points logged earlier by another labelling (``encode`` colours by object) are logged again
    by the beliefs' classes, so a point and its class's ellipse have one colour.
    """
    classes = list(beliefs.classes_)
    _recolour(sink, classes)
    _context(sink, classes)
    timed = _at(sink, iteration)
    chosen = list(beliefs.pairs_) if pairs is None else list(pairs)
    for pair in chosen:
        mean, cov = beliefs.mean(pair), beliefs.covariance_of(pair)
        spread = float(np.sqrt(np.mean(cov[:, 0, 0]))) if mean.shape[1] == 1 else 1.0
        strips, ids, level = belief_strips(mean, cov, spread)
        width = 2.5 if pair == highlight else 1.0
        radii = [rr.Radius.ui_points(width * (1.0 if s == SIGMAS[0] else 0.6)) for s in level]
        sink.rec.log(
            entity("beliefs", pair, "ellipses"),
            rr.LineStrips2D(
                strips,
                class_ids=ids,
                radii=radii,
                labels=[f"{classes[k]} {s:g}σ" for k, s in zip(ids, level, strict=True)],
                show_labels=False,
            ),
            static=not timed,
        )
        centres = (
            mean[:, :2] if mean.shape[1] >= 2 else _positions(mean, np.arange(len(mean)), spread)
        )
        sink.rec.log(
            entity("beliefs", pair, "means"),
            rr.Points2D(
                centres,
                class_ids=np.arange(len(classes), dtype=np.uint16),
                radii=rr.Radius.ui_points(7.0 if pair == highlight else 5.0),
            ),
            static=not timed,
        )
    if "beliefs" not in sink.views:
        dims = {p: int(beliefs.n_features_[list(beliefs.pairs_).index(p)]) for p in chosen}
        _add_beliefs_view(sink, chosen, dims)
    return chosen


def _recolour(sink: Sink, classes: Sequence[Any]) -> None:
    """Re-log the memorised table's points by the task whose labels are ``classes``."""
    table = sink.memo.get("table")
    if table is None or sink.memo.get("classes") == tuple(str(c) for c in classes):
        return
    want = {str(c) for c in classes}
    for task in [*table.tasks, "object"]:
        got = {str(c) for c in table.y_for(task).tolist()} - {""}
        if got and got <= want and task != sink.memo.get("task"):
            log_encoding(sink, table, task, classes=classes)
            return


def log_fit(sink: Sink, table: FeatureTable, task: str, beliefs: PairBeliefs) -> None:
    """What ``tacticli fit`` produced: the table's encodings with the fitted beliefs on top."""
    log_encoding(sink, table, task, classes=beliefs.classes_)
    log_beliefs(sink, beliefs)


# ---------------------------------------------------------------------- ranking
def log_ranking(
    sink: Sink,
    ranking: Sequence[RankedPair],
    *,
    classes: Sequence[Any] | None = None,
    iteration: int | None = None,
    beliefs: PairBeliefs | None = None,
) -> None:
    """Log confusion tensors, the benefit bar chart (best first) and the ranking as text.

    With ``beliefs`` also logs their ellipses, best pair first in the layout.
    """
    if beliefs is not None:
        log_beliefs(sink, beliefs, pairs=[r.pair for r in ranking], iteration=iteration)
        dims = {p: int(beliefs.n_features_[list(beliefs.pairs_).index(p)]) for p in beliefs.pairs_}
        _add_beliefs_view(sink, [r.pair for r in ranking], dims)
    timed = _at(sink, iteration)
    names = [str(c) for c in classes] if classes is not None else None
    for r in ranking[:MAX_CONFUSION]:
        K = np.asarray(r.confusion).shape[0]
        labels = names if names is not None and len(names) == K else [str(k) for k in range(K)]
        matrix(
            sink.rec,
            entity("explore", "confusion", r.pair),
            np.asarray(r.confusion, dtype=np.float64),
            labels,
            labels,
            row_title="class",
            col_title="confused with (Ψ, 1 = indistinguishable)",
            value_range=(0.0, 1.0),
            static=not timed,
        )
    top = ranking[:MAX_BARS]
    hbars(
        sink.rec,
        entity("explore", "benefit"),
        [r.pair for r in top],
        [r.b_biased for r in top],
        axis="biased benefit B"
        + (f" (best {len(top)} of {len(ranking)})" if len(top) < len(ranking) else ""),
        fmt="{:.4f}",
        static=not timed,
    )
    sink.rec.log(
        entity("explore", "ranking"),
        rr.TextDocument(ranking_markdown(ranking, names), media_type="text/markdown"),
        static=not timed,
    )
    if timed and ranking:
        best = ranking[0]
        sink.rec.log(
            entity("explore", "log"),
            rr.TextLog(
                f"iteration {iteration}: best {best.pair} B={best.b_biased:.4f} B̂={best.b_hat:.4f}",
                level="INFO",
            ),
        )
    sink.add_view(
        "explore", explore_view([r.pair for r in ranking]), timeline="iteration" if timed else None
    )


def ranking_markdown(ranking: Sequence[RankedPair], classes: Sequence[str] | None = None) -> str:
    """The ranking as a markdown table: rank (the bar's index + 1), pair and its scores."""
    extra = [
        c for c in ("info_gain", "per_second") if any(getattr(r, c) is not None for r in ranking)
    ]
    head = ["rank", "pair", "B (biased)", "B̂", "U", "n", *extra]
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for i, r in enumerate(ranking):
        cells = [
            str(i + 1),
            r.pair,
            f"{r.b_biased:.4f}",
            f"{r.b_hat:.4f}",
            f"{r.u:.4f}",
            f"{r.n:g}",
        ]
        cells += [f"{getattr(r, c):.4g}" if getattr(r, c) is not None else "" for c in extra]
        rows.append("| " + " | ".join(cells) + " |")
    text = "\n".join(rows)
    if classes:
        text += f"\n\nClasses ({len(classes)}): " + ", ".join(classes)
    return text


# ---------------------------------------------------------------------- evaluation
def log_evaluations(sink: Sink, evaluations: Sequence[Any]) -> None:
    """Best-pair accuracy per task (``tacticli evaluate``): a bar chart of every pair's accuracy,
    best first, at ``evaluate/<task>/accuracy``, and the table as text."""
    calibration: dict[str, Any] = {}
    for ev in evaluations:
        top = list(ev.scores)[:MAX_BARS]
        hbars(
            sink.rec,
            entity("evaluate", ev.task, "accuracy"),
            [s.pair for s in top],
            [s.accuracy for s in top],
            axis="held-out accuracy"
            + (
                f" (best {len(top)} of {len(ev.scores)} pairs)" if len(top) < len(ev.scores) else ""
            ),
            hi=1.0,
            reference=(float(ev.chance), f"chance {ev.chance:.3f}"),
            color=[0, 158, 115],
        )
        rows = "\n".join(
            f"| {i + 1} | {s.pair} | {s.accuracy:.3f} |" for i, s in enumerate(ev.scores)
        )
        text = (
            f"**{ev.task}**: best {ev.best.pair} {ev.best.accuracy:.3f}, mean "
            f"{ev.mean_accuracy:.3f}, chance {ev.chance:.3f}, {len(ev.combinations)} held-out "
            f"combinations\n\n| bar | pair | accuracy |\n|---|---|---|\n{rows}\n"
        )
        sink.rec.log(
            entity("evaluate", ev.task, "table"),
            rr.TextDocument(text, media_type="text/markdown"),
            static=True,
        )
        if ev.best.calibration and "reliability" in ev.best.calibration:
            root = entity("evaluate", ev.task, "calibration")
            title = f"{ev.task}, best pair {ev.best.pair}"
            calibration[ev.task] = log_reliability(sink, root, ev.best.calibration, title)
    sink.add_view(
        "evaluate", evaluate_view([ev.task for ev in evaluations], calibration=calibration)
    )


# ---------------------------------------------------------------------- classification
def log_classification(sink: Sink, result: dict[str, Any], task: str | None = None) -> None:
    """``tacticli classify``: each trial's (or object's) posterior as bars named by class on the
    ``trial`` timeline (line: the uniform prior), the predictions and, with true labels, the
    confusion counts (rows true, columns predicted) with class names, at ``classify/...``."""
    import rerun.blueprint as rrb

    classes = [str(c) for c in result["classes"]]
    rows = result["rows"]
    for i, r in enumerate(rows):
        sink.rec.set_time("trial", sequence=i)
        hbars(
            sink.rec,
            entity("classify", "posterior"),
            classes,
            np.asarray(r["posterior"], dtype=np.float64),
            axis=f"posterior of {r['id']}" + (f" (true {r['true']})" if r["true"] else ""),
            hi=1.0,
            reference=(1.0 / len(classes), "prior"),
            static=False,
        )
        truth = f", true {r['true']}" if r["true"] is not None else ""
        sink.rec.log(
            entity("classify", "log"),
            rr.TextLog(f"{r['id']}: {r['predicted']} (p = {r['p']:.3f}{truth})", level="INFO"),
        )
    text = f"**{task or 'object'}**: {len(classes)} classes, {len(rows)} rows"
    views: list[Any] = [
        rrb.Spatial2DView(origin=entity("classify", "posterior"), name="posterior per class")
    ]
    counts = confusion_counts(rows, classes)
    if counts.sum():
        matrix(
            sink.rec,
            entity("classify", "confusion"),
            counts.astype(np.float64),
            classes,
            classes,
            row_title="true",
            col_title="predicted",
            fmt="{:.0f}",
        )
        views.append(
            rrb.Spatial2DView(origin=entity("classify", "confusion"), name="true x predicted")
        )
        text += (
            f"\n\naccuracy {result['accuracy']:.4g} over {int(counts.sum())} labelled rows"
            f" (chance {1 / len(classes):.3g})"
        )
        if result.get("calibration"):
            views.append(
                log_reliability(
                    sink, entity("classify", "calibration"), result["calibration"], "classify"
                )
            )
    sink.rec.log(
        entity("classify", "summary"),
        rr.TextDocument(text, media_type="text/markdown"),
        static=True,
    )
    sink.add_view(
        "classify",
        rrb.Vertical(
            rrb.Horizontal(*views),
            rrb.Horizontal(
                rrb.TextDocumentView(origin=entity("classify", "summary"), name="summary"),
                rrb.TextLogView(origin=entity("classify", "log"), name="predictions"),
            ),
            row_shares=[3, 1],
            name="classify",
        ),
        timeline="trial",
    )
