"""Encodings, beliefs and rankings (the papers' Fig. 5 and 6, Scimeca's confusion and benefits).

Entities (``<pair>`` is the pair id, e.g. ``a4@3mm``, escaped in the path):

- ``encode/<pair>/points``: Points2D of each trial's first two features, coloured by class
  (class ids and colours from the AnnotationContext on ``encode`` and ``beliefs``).
- ``beliefs/<pair>/ellipses``: LineStrips2D, per class the 1 and 2 sigma ellipses of its
  Gaussian's first two dimensions, from the eigen-decomposition of the covariance (``class_ids``
  say which class a strip is); ``beliefs/<pair>/means``: Points2D of the class means.
  A 1-D pair draws its classes as intervals (mean ± 1 and 2 sigma) on rows y = class index.
- ``explore/confusion/<pair>``: Tensor (K, K) Bhattacharyya confusion Ψ.
- ``explore/benefit``: BarChart of each pair's biased benefit, best first; ``explore/log``:
  TextLog of the ranking (rank, pair, benefits), which names the bars.

Without ``iteration`` everything is static (the result of one command); with it, rows sit on
the ``iteration`` timeline so a replay shows beliefs and rankings change (``highlight`` marks the
pair chosen at that iteration with thicker lines).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import rerun as rr

from tacticli.viz import Sink
from tacticli.viz.blueprints import beliefs_view, entity, explore_view
from tacticli.viz.calibration import log_reliability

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
    timed = _at(sink, iteration)
    out: dict[str, int] = {}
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
    sink.add_view("beliefs", beliefs_view(list(out)))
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
    """Log every pair's class Gaussians as 1 and 2 sigma ellipses plus their means."""
    classes = list(beliefs.classes_)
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
        sink.add_view("beliefs", beliefs_view(chosen))
    return chosen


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
        sink.add_view("beliefs", beliefs_view([r.pair for r in ranking]))
    timed = _at(sink, iteration)
    names = [str(c) for c in classes] if classes is not None else None
    for r in ranking:
        sink.rec.log(
            entity("explore", "confusion", r.pair),
            rr.Tensor(
                np.asarray(r.confusion, dtype=np.float64),
                dim_names=["class", "versus"],
                value_range=[0.0, 1.0],
            ),
            static=not timed,
        )
    sink.rec.log(
        entity("explore", "benefit"),
        rr.BarChart(np.array([r.b_biased for r in ranking], dtype=np.float64), color=[0, 114, 178]),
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
    sink.add_view("explore", explore_view([r.pair for r in ranking]))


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
    import rerun.blueprint as rrb

    views = []
    for ev in evaluations:
        acc = np.array([s.accuracy for s in ev.scores], dtype=np.float64)
        sink.rec.log(
            entity("evaluate", ev.task, "accuracy"),
            rr.BarChart(acc, color=[0, 158, 115]),
            static=True,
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
        views.append(
            rrb.Horizontal(
                rrb.BarChartView(origin=entity("evaluate", ev.task, "accuracy"), name=ev.task),
                rrb.TextDocumentView(origin=entity("evaluate", ev.task, "table"), name="pairs"),
            )
        )
        if ev.best.calibration and "reliability" in ev.best.calibration:
            root = entity("evaluate", ev.task, "calibration")
            title = f"{ev.task}, best pair {ev.best.pair}"
            views.append(log_reliability(sink, root, ev.best.calibration, title))
    sink.add_view("evaluate", rrb.Vertical(*views, name="evaluate"))


# ---------------------------------------------------------------------- classification
def log_classification(sink: Sink, result: dict[str, Any], task: str | None = None) -> None:
    """``tacticli classify``: each trial's (or object's) posterior as a bar chart on the
    ``trial`` timeline, the table of predictions and, with true labels, the confusion counts
    (rows true, columns predicted) at ``classify/...``."""
    import rerun.blueprint as rrb

    classes = list(result["classes"])
    rows = result["rows"]
    for i, r in enumerate(rows):
        sink.rec.set_time("trial", sequence=i)
        sink.rec.log(
            entity("classify", "posterior"),
            rr.BarChart(np.asarray(r["posterior"], dtype=np.float64), color=[0, 114, 178]),
        )
        truth = f", true {r['true']}" if r["true"] is not None else ""
        sink.rec.log(
            entity("classify", "log"),
            rr.TextLog(f"{r['id']}: {r['predicted']} (p = {r['p']:.3f}{truth})", level="INFO"),
        )
    lines = [f"| {i} | {c} |" for i, c in enumerate(classes)]
    text = f"**{task or 'classes'}** (bar i = class i)\n\n| bar | class |\n|---|---|\n"
    text += "\n".join(lines)
    views = [rrb.BarChartView(origin=entity("classify", "posterior"), name="posterior")]
    labelled = [r for r in rows if r["true"] in classes]
    if labelled:
        pos = {c: k for k, c in enumerate(classes)}
        counts = np.zeros((len(classes), len(classes)), dtype=np.float64)
        for r in labelled:
            counts[pos[r["true"]], pos[r["predicted"]]] += 1
        sink.rec.log(
            entity("classify", "confusion"),
            rr.Tensor(counts, dim_names=["true", "predicted"]),
            static=True,
        )
        views.append(
            rrb.TensorView(
                origin=entity("classify", "confusion"),
                name="true x predicted",
                scalar_mapping=rrb.TensorScalarMapping(colormap="Viridis"),
            )
        )
        scored = sum(r["true"] is not None for r in rows)  # as classify_table's accuracy
        text += f"\n\naccuracy {result['accuracy']:.4g} over {scored} labelled rows"
        if result.get("calibration"):
            cal_view = log_reliability(
                sink, entity("classify", "calibration"), result["calibration"], "classify"
            )
            views.insert(-1 if len(views) > 1 else len(views), cal_view)
    sink.rec.log(
        entity("classify", "summary"),
        rr.TextDocument(text, media_type="text/markdown"),
        static=True,
    )
    views.append(rrb.TextDocumentView(origin=entity("classify", "summary"), name="summary"))
    sink.add_view(
        "classify",
        rrb.Vertical(
            rrb.Horizontal(*views[:-1]),
            rrb.Horizontal(
                views[-1], rrb.TextLogView(origin=entity("classify", "log"), name="predictions")
            ),
            name="classify",
        ),
    )
