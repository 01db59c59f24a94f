"""Replays: accuracy curves per policy (Scimeca Fig. 7), chosen pairs, identification posteriors.

Co-optimisation (:func:`log_coopt`), on the ``iteration`` timeline (1..T):

- ``replay/<policy>/accuracy``: mean over seeds of the best-so-far held-out accuracy (Fig. 7's
  "highest running accuracy"); ``replay/<policy>/accuracy/p10`` and ``/p90``: its 10th and 90th
  percentiles over seeds (a band; the CLI prints the bootstrap intervals).
- ``replay/chance``: the chance accuracy 1/K (a flat line).
- ``replay/<policy>/chosen``: index (into the sorted pairs) of the pair seed 0 chose;
  ``replay/<policy>/log``: TextLog of seed 0's decisions (pair, its accuracy, best so far).
- For one (policy, seed), by default the first policy's seed 0, the beliefs are rebuilt from the
  run's recorded draws (the same ``fit`` then ``partial_fit`` the replay made): every pair's
  ellipses at iteration 0, then at each iteration the chosen pair's new ellipses drawn thick (the
  previous choice back to normal) and its gathered trials as ``encode/<pair>/points``.

Identification (:func:`log_identify`), on the ``movement`` timeline (0 = the uniform prior):
``identify/<presentation>/posterior/<object>`` one scalar series per object, coloured as in
``identify/legend``; ``identify/log`` the decisions (movement made, claim, truth);
``identify/summary/<policy>/<arm>``: over every run's validation presentations, the fraction
identified correctly within m movements (m = 1..budget; its last value is the accuracy), with
``identify/summary/chance``; ``identify/table``: accuracy and mean movements per policy and arm;
``identify/calibration/<policy>/<arm>``: beside them, the reliability diagram of the same
presentations (:mod:`tacticli.viz.calibration`: each presentation's final max posterior binned,
the fraction of its claims that were right, the threshold, and the wrong-claim rate at it with
its 95 % interval, ECE and Brier score as the CLI prints them).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import rerun as rr

from tacticli.replay.identify import identify_calibration
from tacticli.viz import Sink
from tacticli.viz.beliefs import PALETTE, class_color, log_beliefs
from tacticli.viz.blueprints import beliefs_view, entity, identify_view, replay_view
from tacticli.viz.calibration import log_reliability
from tacticli.viz.charts import legend

if TYPE_CHECKING:
    from tacticli.replay import CooptResult, CooptRun, IdentifyResult

PERCENTILES = (10.0, 90.0)


def _iterations(n: int) -> list[rr.TimeColumn]:
    return [rr.TimeColumn("iteration", sequence=np.arange(1, n + 1))]


def _series(
    sink: Sink, path: str, values: np.ndarray, name: str, color: Any, width: float = 2.0
) -> None:
    sink.rec.log(path, rr.SeriesLines(names=[name], colors=[color], widths=[width]), static=True)
    ok = np.isfinite(values)
    sink.rec.send_columns(
        path,
        indexes=[rr.TimeColumn("iteration", sequence=np.arange(1, len(values) + 1)[ok])],
        columns=rr.Scalars.columns(scalars=values[ok]),
    )


def accuracy_matrix(runs: Sequence[CooptRun]) -> np.ndarray:
    """(seeds, T) best-so-far accuracies, NaN after a run stopped early (every pair exhausted)."""
    T = max((r.iterations for r in runs), default=0)
    out = np.full((len(runs), T), np.nan)
    for i, r in enumerate(runs):
        out[i, : r.iterations] = r.best_so_far
    return out


def log_coopt(
    sink: Sink,
    result: CooptResult,
    *,
    root: str = "replay",
    beliefs_of: tuple[str, int] | None = None,
    show_beliefs: bool = True,
) -> dict[str, np.ndarray]:
    """Log a co-optimisation result; returns the logged mean accuracy curve per policy."""
    data = result.data
    pairs = list(data.pairs)
    curves: dict[str, np.ndarray] = {}
    for j, policy in enumerate(result.policies):
        runs = sorted(result.runs_of(policy), key=lambda r: r.seed)
        if not runs:
            continue
        A = accuracy_matrix(runs)
        color = PALETTE[j % len(PALETTE)].tolist()
        with np.errstate(all="ignore"):
            mean = np.nanmean(A, axis=0) if len(A) else np.zeros(0)
        curves[policy] = mean
        base = entity(*root.split("/"), policy)
        _series(sink, f"{base}/accuracy", mean, f"{policy} (mean of {len(runs)})", color)
        if len(runs) > 1:
            for q in PERCENTILES:
                band = np.nanpercentile(A, q, axis=0)
                _series(sink, f"{base}/accuracy/p{q:g}", band, f"{policy} p{q:g}", color, width=0.5)
        first = runs[0]
        idx = np.array([pairs.index(p) for p in first.chosen], dtype=float)
        sink.rec.log(
            f"{base}/chosen",
            rr.SeriesPoints(names=[f"{policy} seed {first.seed}"], colors=[color]),
            static=True,
        )
        if len(idx):
            sink.rec.send_columns(
                f"{base}/chosen",
                indexes=_iterations(len(idx)),
                columns=rr.Scalars.columns(scalars=idx),
            )
            text = [
                f"{policy} seed {first.seed}: chose {p} (accuracy {a:.3f}, best so far {b:.3f})"
                for p, a, b in zip(first.chosen, first.accuracy, first.best_so_far, strict=True)
            ]
            sink.rec.send_columns(
                f"{base}/log",
                indexes=_iterations(len(text)),
                columns=rr.TextLog.columns(text=text, level=["INFO"] * len(text)),
            )
    T = max((len(c) for c in curves.values()), default=0)
    if T and len(data.classes):
        chance = 1.0 / len(data.classes)
        _series(
            sink, f"{entity(*root.split('/'))}/chance", np.full(T, chance), "chance", [150] * 3, 1.0
        )
    sink.add_view(
        f"replay:{root}", replay_view(list(result.policies), root=root), timeline="iteration"
    )
    if show_beliefs and result.runs:
        policy, seed = beliefs_of or (result.policies[0], 0)
        run = next((r for r in result.runs_of(policy) if r.seed == seed), None)
        if run is not None and run.initial_rows is not None and run.drawn is not None:
            log_coopt_beliefs(sink, result, run)
    return curves


def log_coopt_results(sink: Sink, results: Sequence[CooptResult]) -> None:
    """Several tasks' results (``replay coopt --task A --task B``): ``replay/<task>/<policy>/...``
    when there are several, ``replay/<policy>/...`` for one; beliefs of the first task only."""
    for i, r in enumerate(results):
        root = "replay" if len(results) == 1 else f"replay/{r.data.task}"
        log_coopt(sink, r, root=root, show_beliefs=i == 0)


def log_coopt_beliefs(sink: Sink, result: CooptResult, run: CooptRun) -> None:
    """Rebuild one run's beliefs from its draws and log them per iteration (chosen pair thick)."""
    from tacticli.beliefs import PairBeliefs

    d = result.data
    names = np.asarray(d.pairs, dtype=object)
    init = run.initial_rows.reshape(-1)
    beliefs = PairBeliefs(covariance=d.covariance, density=d.density, classes=list(d.classes))
    beliefs.fit(d.X[init], d.y[init], names[d.pair[init]])
    classes = [str(c) for c in beliefs.classes_]
    index = {c: k for k, c in enumerate(classes)}
    gathered = {p: list(run.initial_rows[i]) for i, p in enumerate(d.pairs)}

    def points(pair: str, it: int) -> None:
        rows = np.asarray(gathered[pair])
        dims = int(beliefs.n_features_[list(beliefs.pairs_).index(pair)])
        X = d.X[rows][:, beliefs.columns(pair)][:, : min(dims, 2)]
        ids = np.array([index[str(c)] for c in d.y[rows]], dtype=np.uint16)
        if X.shape[1] == 1:
            sd = float(np.sqrt(np.mean(beliefs.covariance_of(pair)[:, 0, 0])))
            X = np.stack([X[:, 0], ids * sd], axis=1)
        sink.rec.set_time("iteration", sequence=it)
        sink.rec.log(
            entity("encode", pair, "points"),
            rr.Points2D(X, class_ids=ids, radii=rr.Radius.ui_points(4.0)),
        )

    log_beliefs(sink, beliefs, iteration=0)
    for p in d.pairs:
        points(p, 0)
    previous = None
    for t, (pair, rows) in enumerate(zip(run.chosen, run.drawn, strict=True), start=1):
        beliefs.partial_fit(d.X[rows], d.y[rows], pair)
        gathered[pair].extend(int(r) for r in rows)
        if previous is not None and previous != pair:
            log_beliefs(sink, beliefs, pairs=[previous], iteration=t)
        log_beliefs(sink, beliefs, pairs=[pair], iteration=t, highlight=pair)
        points(pair, t)
        previous = pair
    order = sorted(d.pairs, key=lambda p: -d.full_accuracy[list(d.pairs).index(p)])
    sink.add_view(
        "beliefs", beliefs_view(order, classes=len(classes)), timeline="iteration", priority=10
    )


# ---------------------------------------------------------------------- identification
def log_presentation(
    sink: Sink,
    name: str,
    posteriors: np.ndarray,
    classes: Sequence[str],
    *,
    movements: Sequence[str] = (),
    truth: str | None = None,
    claim: str | None = None,
) -> None:
    """One identification: ``posteriors`` (S + 1, K), row 0 the prior, row s after movement s."""
    P = np.asarray(posteriors, dtype=float)
    steps = np.arange(P.shape[0])
    for k, c in enumerate(classes):
        path = entity("identify", name, "posterior", str(c))
        width = 3.0 if c == truth else 1.0
        sink.rec.log(
            path,
            rr.SeriesLines(names=[str(c)], colors=[class_color(k).tolist()], widths=[width]),
            static=True,
        )
        sink.rec.send_columns(
            path,
            indexes=[rr.TimeColumn("movement", sequence=steps)],
            columns=rr.Scalars.columns(scalars=P[:, k]),
        )
    if movements:
        text = [
            f"{name}: movement {s} {m} -> max posterior {P[s].max():.3f}"
            f" ({classes[int(np.argmax(P[s]))]})"
            for s, m in enumerate(movements, start=1)
        ]
        if claim is not None:
            text[-1] += f"; claims {claim}" + ("" if truth is None else f", truth {truth}")
        sink.rec.send_columns(
            entity("identify", "log"),
            indexes=[rr.TimeColumn("movement", sequence=np.arange(1, len(text) + 1))],
            columns=rr.TextLog.columns(
                text=text, level=["INFO" if claim is None or claim == truth else "WARN"] * len(text)
            ),
        )


def within_movements(presentations: Sequence[Any], budget: int) -> np.ndarray:
    """(budget,) fraction of ``presentations`` whose claim is right and made within m movements,
    m = 1..budget (a presentation that used more counts as not yet identified)."""
    n = max(len(presentations), 1)
    used = np.array([len(p.movements) for p in presentations], dtype=int)
    right = np.array([p.claim == p.truth for p in presentations], dtype=bool)
    m = np.arange(1, budget + 1)
    return ((used[None, :] <= m[:, None]) & right[None, :]).sum(axis=1) / n


def log_identify_summary(sink: Sink, result: IdentifyResult) -> list[dict[str, Any]]:
    """Accuracy against movements per policy and arm, over every run's validation presentations."""
    budget = int(result.options.get("budget", 0)) or max(
        (len(p.movements) for r in result.runs for p in r.presentations), default=1
    )
    rows: list[dict[str, Any]] = []
    arms = sorted(
        {p.arm for r in result.runs for p in r.presentations}, key=lambda a: a != "corrected"
    )
    for j, policy in enumerate(result.policies):
        runs = [r for r in result.runs if r.policy == policy]
        for arm in arms:
            ps = [p for r in runs for p in r.presentations if p.arm == arm and p.phase == "test"]
            if not ps:
                continue
            curve = within_movements(ps, budget)
            name = f"{policy} {arm}"
            path = entity("identify", "summary", policy, arm)
            color = PALETTE[j % len(PALETTE)].tolist()
            sink.rec.log(
                path,
                rr.SeriesLines(
                    names=[name], colors=[color], widths=[2.5 if arm == "corrected" else 1.0]
                ),
                static=True,
            )
            sink.rec.send_columns(
                path,
                indexes=[rr.TimeColumn("movement", sequence=np.arange(1, budget + 1))],
                columns=rr.Scalars.columns(scalars=curve),
            )
            rows.append(
                {
                    "policy": policy,
                    "arm": arm,
                    "accuracy": float(curve[-1]),
                    "movements": float(np.mean([len(p.movements) for p in ps])),
                    "presentations": len(ps),
                }
            )
    if rows and len(result.data.classes):
        path = entity("identify", "summary", "chance")
        sink.rec.log(path, rr.SeriesLines(names=["chance"], colors=[[150] * 3]), static=True)
        sink.rec.send_columns(
            path,
            indexes=[rr.TimeColumn("movement", sequence=np.arange(1, budget + 1))],
            columns=rr.Scalars.columns(scalars=np.full(budget, 1.0 / len(result.data.classes))),
        )
    table = "| policy | arm | accuracy | movements | presentations |\n|---|---|---|---|---|\n"
    table += "\n".join(
        f"| {r['policy']} | {r['arm']} | {r['accuracy']:.1%} | {r['movements']:.2f} |"
        f" {r['presentations']} |"
        for r in rows
    )
    sink.rec.log(
        entity("identify", "table"),
        rr.TextDocument(
            "Validation over every run: accuracy, and movements per identification.\n\n" + table,
            media_type="text/markdown",
        ),
        static=True,
    )
    return rows


def log_identify(
    sink: Sink,
    result: IdentifyResult,
    *,
    policy: str | None = None,
    seed: int = 0,
    max_presentations: int = 20,
) -> list[str]:
    """Log the summary of every run, then the validation presentations of one (policy, seed)
    run, corrected arm first; returns the presentations' names.

    Needs each presentation's posterior trajectory (``Presentation.posteriors``, (S + 1, K));
    presentations without it get only their decision line.
    """
    log_identify_summary(sink, result)
    calibration = [
        log_reliability(
            sink, entity("identify", "calibration", policy, arm), cal, f"{policy} {arm}"
        )
        for policy, arm, cal in identify_calibration(result)
    ]
    classes = [str(c) for c in result.data.classes]
    legend(
        sink.rec,
        entity("identify", "legend"),
        classes,
        [class_color(k).tolist() for k in range(len(classes))],
    )
    policy = policy or result.policies[0]
    run = next((r for r in result.runs if r.policy == policy and r.seed == seed), None)
    names: list[str] = []
    view = functools.partial(identify_view, classes=len(classes), calibration=calibration)
    if run is None:
        sink.add_view("identify", view(names), timeline="movement")
        return names
    shown = sorted(run.presentations, key=lambda p: (p.arm != "corrected", p.phase != "test"))
    for p in shown[:max_presentations]:
        name = f"{policy}-{p.arm}-{p.phase}-{p.index}"
        post = getattr(p, "posteriors", None)
        if post:
            log_presentation(
                sink,
                name,
                np.asarray(post),
                classes,
                movements=p.movements,
                truth=p.truth,
                claim=p.claim,
            )
            names.append(name)
        else:
            sink.rec.set_time("movement", sequence=len(p.movements))
            sink.rec.log(
                entity("identify", "log"),
                rr.TextLog(
                    f"{name}: {' '.join(p.movements)} -> claims {p.claim}"
                    f" (p={p.max_posterior:.3f}), truth {p.truth}",
                    level="INFO" if p.correct else "WARN",
                ),
            )
    sink.add_view("identify", view(names), timeline="movement")
    return names
