"""Reliability diagrams: how often claims at each confidence were right.

Entities under ``<root>`` (e.g. ``classify/calibration`` or ``evaluate/<task>/calibration``):

- ``<root>/diagonal``: LineStrips2D from (0, 0) to (1, 1), where a calibrated belief lies.
- ``<root>/curve``: LineStrips2D through the bins' (mean confidence, accuracy);
  ``<root>/bins``: Points2D at those points, radius growing with the bin's trial count.
- ``<root>/threshold``: LineStrips2D, the vertical line at the claim threshold.
- ``<root>/summary``: TextDocument with the wrong-claim rate at the threshold and its 95 %
  interval, ECE, Brier score and the bins as a table.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import rerun as rr

from tacticli.viz import Sink


def summary_markdown(title: str, cal: Mapping[str, Any]) -> str:
    """The calibration summary as markdown (also used in recipe reports)."""
    from tacticli.beliefs.calibration import format_rate

    ece = "n/a" if cal.get("ece") is None else f"{cal['ece']:.4f}"
    brier = "n/a" if cal.get("brier") is None else f"{cal['brier']:.4f}"
    rel = cal["reliability"]
    rows = "\n".join(
        f"| {lo:.1f}-{hi:.1f} | {n} | {c:.3f} | {a:.3f} |"
        for lo, hi, n, c, a in zip(
            rel["bin_low"], rel["bin_high"], rel["count"], rel["confidence"], rel["accuracy"],
            strict=True,
        )
    )  # fmt: skip
    return (
        f"**{title}**: wrong claims at p >= {cal['threshold']:g}: {format_rate(cal)} "
        f"(95 % Clopper-Pearson); ECE {ece}; Brier {brier}\n\n"
        f"| confidence | trials | mean confidence | accuracy |\n|---|---|---|---|\n{rows}\n"
    )


def log_reliability(sink: Sink, root: str, cal: Mapping[str, Any], title: str = "") -> Any:
    """Log one reliability diagram at ``root``; returns its blueprint view (a Horizontal)."""
    import rerun.blueprint as rrb

    rel = cal["reliability"]
    conf = np.asarray(rel["confidence"], dtype=np.float64)
    acc = np.asarray(rel["accuracy"], dtype=np.float64)
    count = np.asarray(rel["count"], dtype=np.float64)
    rec = sink.rec
    diagonal = rr.LineStrips2D([[[0.0, 0.0], [1.0, 1.0]]], colors=[[150, 150, 150]])
    rec.log(f"{root}/diagonal", diagonal, static=True)
    t = float(cal["threshold"])
    line = rr.LineStrips2D([[[t, 0.0], [t, 1.0]]], colors=[[213, 94, 0]])
    rec.log(f"{root}/threshold", line, static=True)
    if len(conf):
        pts = np.stack([conf, acc], axis=1)
        rec.log(f"{root}/curve", rr.LineStrips2D([pts], colors=[[0, 114, 178]]), static=True)
        radii = 0.005 + 0.02 * np.sqrt(count / count.max())
        labels = [f"{int(n)} trials" for n in count]
        rec.log(
            f"{root}/bins",
            rr.Points2D(pts, radii=radii, colors=[[0, 114, 178]], labels=labels),
            static=True,
        )
    rec.log(
        f"{root}/summary",
        rr.TextDocument(summary_markdown(title or root, cal), media_type="text/markdown"),
        static=True,
    )
    return rrb.Horizontal(
        rrb.Spatial2DView(origin=root, name=f"{title or root}: accuracy vs confidence"),
        rrb.TextDocumentView(origin=f"{root}/summary", name="calibration"),
    )
