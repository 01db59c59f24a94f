"""Shared set-up of the live tests: a small simulated Xu rig, its beliefs, a bridge on a pty."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

from tacticli.beliefs import PairBeliefs, write_beliefs
from tacticli.encode import BioTacFeatures
from tacticli.rig import emulate as em
from tacticli.sim import XU2013_OBJECTS, simulate_biotac
from tacticli.store import write_session

OBJECTS = ("copper", "foam", "wood")
SESSION = "experiment_1"  # the Scimeca recordings the live tests replay


def xu_session(tmp: Path, trials: int = 3, sessions: int = 2, sent: bool = True):
    """(recording, features table, beliefs file fitted on day1) of three Xu objects; ``sent``:
    the recording at the wire's precision (µs times, f32 displacement), as a session recorded
    by ``acquire serial`` is, so the live loop's features are the table's to the last bit."""
    objs = [o for o in XU2013_OBJECTS if o.name in OBJECTS]
    recorded = list(simulate_biotac(objs, trials=trials, sessions=sessions, seed=0))
    if sent:
        recorded = [em.as_sent(t) for t in recorded]
    src = tmp / "xu.mcap"
    write_session(src, recorded)
    table = BioTacFeatures().fit_transform(recorded)
    day1 = table.session == "day1"
    b = PairBeliefs(classes=sorted(OBJECTS)).fit(
        table.X[day1], table.object[day1], table.pair[day1]
    )
    path = tmp / "xu.beliefs.npz"
    write_beliefs(path, b, task="object", durations_s=durations(table), encoder=table.encoder)
    return recorded, table, path


def durations(table) -> dict[str, float]:
    return {p: float(np.median(table.duration_s[table.pair == p])) for p in table.pairs}


def replay_memory(data, table, path: Path, *, seed: int, train: str, n_train: int, task=None):
    """Write the beliefs ``replay identify`` fits for run 0 of ``seed`` (its memory draw, in its
    row order: the calibration's cross-validation folds follow the row order) to ``path``."""
    from tacticli.replay.common import children, spawn_seeds

    rng = np.random.default_rng(children(spawn_seeds(seed, 1)[0], 5)[0])
    mem = []
    for o in range(len(data.objects)):
        for m in range(len(data.movements)):
            r = data.rows[(train, o, m)]
            mem.extend(rng.permutation(r)[: min(n_train, len(r))].tolist())
    names = np.asarray(data.movements, dtype=object)
    b = PairBeliefs(covariance=data.covariance, density=data.density, classes=list(data.classes))
    b.fit(data.X[mem], data.y[mem], names[data.movement[mem]])
    meta = {"task": task or "object", "durations_s": durations(table), "encoder": table.encoder}
    write_beliefs(path, b, **meta)
    return path


class BridgeThread:
    """A commanded emulator on a pty, served from a thread until the reader leaves."""

    def __init__(self, pools: em.Pools, **kw) -> None:
        self.pty = em.PtyPort()
        self.bridge = em.Bridge(self.pty, pools, **kw)
        self.thread = threading.Thread(target=self.bridge.run, daemon=True)

    @property
    def path(self) -> str:
        return self.pty.path

    def __enter__(self) -> BridgeThread:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.thread.join(20)
        self.pty.close()
