"""Live identification loop overhead: from a trial's last frame to the next command.

60 objects x 4 movements, d = 30 features (PCA of 10 CySkin frames x 7 taxels per pair), bayes
policy, over a real pty against the commanded emulator. The loop's overhead (encode the trial,
update the posterior, write the decision, rank the movements, send the command) is measured on
the CLI's path (``explore_identify``), beside the encoder and the ranking timed alone in the
same run. Target: median overhead < 50 ms, also with the live view attached (``--rrd``: the
session drawn into an .rrd as it runs, :class:`tacticli.viz.live.LiveView`), run side by side.
    python benchmarks/bench_live.py [--presentations 8]
"""

from __future__ import annotations

import argparse
import contextlib
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from _harness import print_table, timeit_median, verdict

from tacticli.beliefs import PairBeliefs, write_beliefs
from tacticli.encode import PairPCA
from tacticli.live.identify import LiveOptions, explore_identify
from tacticli.records import Morphology, Movement, Stream, Trial
from tacticli.replay.session import Identifier
from tacticli.rig import emulate as em
from tacticli.rig import serial as acq

N_OBJECTS, N_MOVES, D, FRAMES, TAXELS, TRIALS = 60, 4, 30, 10, 7, 6
TARGET_MS = 50.0


def trials(seed: int = 0) -> list[Trial]:
    """Per object and movement, ``TRIALS`` touches around an object-specific frame pattern."""
    rng = np.random.default_rng(seed)
    centre = rng.normal(0, 15, (N_OBJECTS, N_MOVES, FRAMES, TAXELS))
    t = np.arange(FRAMES, dtype=np.int64) * 20_000_000
    out = []
    for o in range(N_OBJECTS):
        for m in range(N_MOVES):
            for k in range(TRIALS):
                tax = 20000 + np.rint(centre[o, m] + rng.normal(0, 40, (FRAMES, TAXELS)))
                out.append(
                    Trial(
                        f"o{o}-m{m}-{k}",
                        "cyskin",
                        f"o{o:02d}",
                        Movement(f"m{m}", "press"),
                        Morphology(),
                        session="s",
                        streams={"cyskin/0": Stream(t, {"taxels": tax.astype(np.int64)})},
                    )
                )
    return out


def session(data, beliefs: Path, tmp: Path, presentations: int, rrd: bool):
    """One live session against the emulator on a pty; (result, wall seconds)."""
    pools = em.Pools(data, np.random.default_rng(1), object="o07")
    pty = em.PtyPort()
    bridge = em.Bridge(pty, pools)
    th = threading.Thread(target=bridge.run, daemon=True)
    th.start()
    port = acq.open_port(pty.path)
    opt = LiveOptions(budget=N_MOVES, threshold=1.0, presentations=presentations)
    with contextlib.ExitStack() as stack:
        observer = None
        if rrd:
            from tacticli.viz import Sink
            from tacticli.viz.live import LiveView

            observer = LiveView(stack.enter_context(Sink(tmp / "live.rrd", command="bench")))
        t0 = time.perf_counter()
        res = explore_identify(port, tmp / f"live-{rrd}.mcap", beliefs, sensor="cyskin",
                               session="bench", options=opt, observer=observer)  # fmt: skip
        wall = time.perf_counter() - t0
    port.close()
    th.join(10)
    pty.close()
    return res, wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presentations", type=int, default=8)
    args = ap.parse_args()
    data = trials()
    enc = PairPCA(n_components=D)
    table = enc.fit_transform(data)
    b = PairBeliefs(covariance="diag", calibration="none").fit(table.X, table.object, table.pair)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "b.npz"
        write_beliefs(path, b, task="object", encoder=table.encoder)
        res, wall = session(data, path, Path(tmp), args.presentations, rrd=False)
        res_v, wall_v = session(data, path, Path(tmp), args.presentations, rrd=True)
    one = [data[0]]
    t_enc = timeit_median(lambda: enc.transform(one), repeat=20, warmup=2) * 1e3
    ident = Identifier(b, policy="bayes", budget=N_MOVES)
    t_rank = timeit_median(ident.choose, repeat=20, warmup=2) * 1e3
    x = table.X[0]

    def update() -> None:
        ident.begin()
        ident.observe(ident.choose(), x)

    t_upd = timeit_median(update, repeat=20, warmup=2) * 1e3 - t_rank
    over = np.asarray(res.overhead_ms)
    med = float(np.median(over))
    rows = [
        {"what": "loop overhead, last frame -> next command (median)", "ms": round(med, 2)},
        {"what": "loop overhead (95th percentile)", "ms": round(float(np.percentile(over, 95)), 2)},
        {"what": "encoder alone (one trial)", "ms": round(t_enc, 2)},
        {"what": "ranking alone (bayes, 4 movements x 60 classes)", "ms": round(t_rank, 2)},
        {"what": "posterior update alone", "ms": round(t_upd, 2)},
    ]
    alone = t_enc + t_rank + t_upd
    rows.append({"what": "overhead / (encoder + ranking + update)", "ms": round(med / alone, 2)})
    over_v = np.asarray(res_v.overhead_ms)
    med_v = float(np.median(over_v))
    rows += [
        {"what": "with the live view (--rrd): loop overhead (median)", "ms": round(med_v, 2)},
        {
            "what": "with the live view: 95th percentile",
            "ms": round(float(np.percentile(over_v, 95)), 2),
        },
        {"what": "with / without the live view (medians)", "ms": round(med_v / med, 2)},
    ]
    print_table(
        f"live loop: {N_OBJECTS} objects x {N_MOVES} movements, d = {D}; "
        f"{len(over)} steps, {res.trials} trials in {wall:.1f} s ({wall_v:.1f} s with the view)",
        rows,
    )
    print(f"target: median overhead < {TARGET_MS:g} ms: {verdict(med < TARGET_MS)}")
    print(f"target with the live view: < {TARGET_MS:g} ms: {verdict(med_v < TARGET_MS)}")


if __name__ == "__main__":
    main()
