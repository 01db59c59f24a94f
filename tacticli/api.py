"""tacticli from Python: the same steps as the shell commands, on arrays and records.

Every function here is what a ``tacticli`` command calls, with files or in-memory objects in
and records out; ``import tacticli as tl`` exposes them (imported on first use, so
``import tacticli`` stays instant). A study in eight lines, on the simulated Scimeca rig:

>>> import tempfile, pathlib
>>> import tacticli as tl
>>> folder = pathlib.Path(tempfile.mkdtemp())
>>> _ = tl.simulate("cyskin", folder / "sim.mcap", repeats=2, seed=0)
>>> session = tl.open_session(folder / "sim.mcap")
>>> table = tl.encode_trials(session, "pca", components=2)
>>> beliefs = tl.fit_beliefs(table, "texture")
>>> best = tl.rank(beliefs)[0]
>>> 1 / 2 <= best.b_hat <= 1          # two texture classes: B-hat lies in [1/K, 1]
True

The functions: :func:`simulate`, :func:`open_session`, :func:`read_table` (and
``FeatureTable.to_pandas``), :func:`encode_trials`, :func:`fit_beliefs`, :func:`rank`,
:func:`classify`, :func:`replay_coopt`, :func:`replay_identify`. Errors are
:class:`tacticli.errors.TacticliError` with the same one-line messages the shell prints.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tacticli.records import Trial

PathLike = str | os.PathLike[str]


def simulate(sensor: str, output: PathLike, **options: Any) -> list[dict[str, Any]]:
    """Record a simulated study (``tacticli acquire sim``): ``sensor`` is ``cyskin`` or
    ``biotac``; options as the command's (``repeats``, ``sessions``, ``seed``, ...).
    Returns one summary row per file written.

    >>> import tempfile, pathlib, tacticli as tl
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "bio.mcap"
    >>> rows = tl.simulate("biotac", out, repeats=1, sessions=1, seed=0)
    >>> rows[0]["trials"]             # 10 objects x 3 movements (Xu 2013)
    30
    """
    from tacticli.sim import record_simulation

    return record_simulation(sensor, output, **options)


@dataclass
class Session:
    """The trials of a session file or a folder of them (read once, on first use).

    ``trials`` is a list of :class:`tacticli.records.Trial`; ``problems`` lists anything the
    reader could not read (a damaged chunk, an unfinished file).
    """

    path: Path
    filters: dict[str, Any] = field(default_factory=dict)
    _trials: list[Trial] | None = field(default=None, repr=False)
    problems: list[str] = field(default_factory=list)

    @property
    def trials(self) -> list[Trial]:
        if self._trials is None:
            from tacticli.store import ReadReport, read_trials

            reports: list[ReadReport] = []
            self._trials = read_trials(self.path, reports=reports, **self.filters)
            self.problems = [p for r in reports for p in r.problems]
        return self._trials

    def __iter__(self) -> Iterator[Trial]:
        return iter(self.trials)

    def __len__(self) -> int:
        return len(self.trials)

    @property
    def objects(self) -> list[str]:
        return sorted({t.object for t in self.trials})

    @property
    def pairs(self) -> list[str]:
        return sorted({t.pair for t in self.trials})

    def to_pandas(self) -> Any:
        """One row per trial: its id, labels, movement, morphology, session and frame counts."""
        pd = _pandas()
        rows = []
        for t in self.trials:
            row = {
                "trial_id": t.trial_id,
                "object": t.object,
                "movement": t.movement.id,
                "morphology": t.morphology.id,
                "pair": t.pair,
                "session": t.session,
                "start_ns": t.start_ns,
                "complete": t.complete,
            }
            row.update({f"label:{k}": v for k, v in t.labels.items() if k != "object"})
            row.update({f"frames:{k}": len(s) for k, s in t.streams.items()})
            rows.append(row)
        return pd.DataFrame(rows)


def open_session(path: PathLike, **filters: Any) -> Session:
    """A session file or a folder of them; ``filters`` as ``read_trials`` takes them
    (``objects``, ``movements``, ``morphologies``, ``sessions``: collections of names).

    >>> import tempfile, pathlib, tacticli as tl
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "sim.mcap"
    >>> _ = tl.simulate("cyskin", out, repeats=1, seed=0)
    >>> s = tl.open_session(out, objects=["rrh", "sss"])
    >>> len(s), s.objects, len(s.pairs)
    (54, ['rrh', 'sss'], 27)
    >>> df = s.to_pandas()
    >>> df.groupby("object")["label:texture"].first().to_dict()
    {'rrh': 'rough', 'sss': 'smooth'}
    """
    return Session(Path(path), dict(filters))


def read_table(path: PathLike) -> Any:
    """A features table (``.parquet`` or ``.csv``) as a :class:`tacticli.features.FeatureTable`;
    ``table.to_pandas()`` gives a named wide frame.

    >>> import tempfile, pathlib, tacticli as tl
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> _ = tl.simulate("cyskin", d / "sim.mcap", repeats=2, seed=0)
    >>> tl.write_table(tl.encode_trials(tl.open_session(d / "sim.mcap"), "pca"), d / "t.parquet")
    >>> t = tl.read_table(d / "t.parquet")
    >>> df = t.to_pandas()
    >>> len(df), list(df.columns[-2:])
    (432, ['a8@5mm:pc1', 'a8@5mm:pc2'])
    """
    from tacticli.features import read_table as _read

    return _read(path)


def write_table(table: Any, path: PathLike) -> None:
    """Write a features table as Parquet or CSV (by extension), with its encoder."""
    from tacticli.features import write_table as _write

    _write(table, path)


def encode_trials(
    trials: Session | Iterable[Trial] | PathLike | Any, method: str, **options: Any
) -> Any:
    """Fit an encoder and encode (``tacticli encode METHOD``): ``trials`` is a session, trials,
    a file, or a features table (for ``lda`` and ``standard``); ``method`` is ``pca``,
    ``biotac``, ``lda`` or ``standard``; options as the command's (``components``, ``features``,
    ``task``, ...). The fitted encoder travels with the table.

    >>> import tempfile, pathlib, tacticli as tl
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "bio.mcap"
    >>> _ = tl.simulate("biotac", out, repeats=2, sessions=1, seed=0)
    >>> table = tl.encode_trials(out, "biotac")
    >>> len(table), table.pairs
    (60, ['press@none', 'slide@none', 'static@none'])
    """
    from tacticli.encode import make_encoder
    from tacticli.features import FeatureTable

    data: Any = trials
    if isinstance(data, str | os.PathLike):
        is_table = Path(data).suffix.lower() in (".parquet", ".csv")
        data = read_table(data) if is_table else open_session(data)
    if not isinstance(data, FeatureTable):
        data = list(data)
    return make_encoder(method, **options).fit_transform(data)


def fit_beliefs(table: Any, task: str, **params: Any) -> Any:
    """Fit one class-conditional belief per pair (``tacticli fit``); ``task`` is a label
    column or ``object``; params as the command's (``covariance``, ``density``, ...).

    >>> import tempfile, pathlib, tacticli as tl
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "sim.mcap"
    >>> _ = tl.simulate("cyskin", out, repeats=1, seed=0)
    >>> b = tl.fit_beliefs(tl.encode_trials(out, "pca"), "stiffness")
    >>> b.classes_.tolist(), len(b.pairs_)
    (['hard', 'soft'], 27)
    """
    from tacticli.beliefs import fit_table

    if isinstance(table, str | os.PathLike):
        table = read_table(table)
    return fit_table(table, task, **params)


def rank(beliefs: Any, prior: Any | None = None, **options: Any) -> list[Any]:
    """Score every pair by how well it separates the classes, best first (``tacticli rank``):
    a list of :class:`tacticli.explore.RankedPair` (``pair``, ``b_hat``, ``b_biased``, ``u``,
    ``confusion``, ...). ``prior``: class probabilities in ``beliefs.classes_`` order.

    >>> import tempfile, pathlib, tacticli as tl
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "sim.mcap"
    >>> _ = tl.simulate("cyskin", out, repeats=1, seed=0)
    >>> ranked = tl.rank(tl.fit_beliefs(tl.encode_trials(out, "pca"), "geometry"))
    >>> len(ranked), ranked[0].b_hat >= ranked[-1].b_hat, ranked[0].confusion.shape
    (27, True, (2, 2))
    """
    from tacticli.explore import rank as _rank

    return _rank(beliefs, prior, **options)


def classify(beliefs: Any, table: Any, task: str | None = None, **options: Any) -> dict[str, Any]:
    """Posterior class of every trial, or of every object with ``per_object=True``
    (``tacticli classify``): ``{"classes", "rows", "accuracy"}``.

    >>> import tempfile, pathlib, tacticli as tl
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> _ = tl.simulate("cyskin", d / "a.mcap", repeats=1, seed=0)
    >>> table = tl.encode_trials(d / "a.mcap", "pca")
    >>> res = tl.classify(tl.fit_beliefs(table, "texture"), table, "texture", per_object=True)
    >>> len(res["rows"]), sorted(res["rows"][0])[:3]
    (8, ['id', 'p', 'pairs'])
    """
    from tacticli.beliefs import classify_table

    return classify_table(beliefs, table, task, **options)


def replay_coopt(table: Any, task: str, policies: Sequence[str] = ("bayes", "systematic"),
                 n_seeds: int = 10, **options: Any) -> Any:  # fmt: skip
    """Scimeca's co-optimisation replayed offline over seeds (``tacticli replay coopt``).

    >>> import tempfile, pathlib, tacticli as tl
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "sim.mcap"
    >>> _ = tl.simulate("cyskin", out, repeats=2, seed=0)
    >>> res = tl.replay_coopt(tl.encode_trials(out, "pca"), "texture", n_seeds=2, iterations=5)
    >>> sorted(res.policies), len(res.runs_of("bayes"))
    (['bayes', 'systematic'], 2)
    """
    from tacticli.replay import replay_coopt as _replay

    return _replay(table, task, policies, n_seeds, **options)


def replay_identify(table: Any, policies: Sequence[str] = ("bayes", "random"),
                    n_seeds: int = 5, **options: Any) -> Any:  # fmt: skip
    """Xu's identification replayed offline (``tacticli replay identify``): give
    ``train_session`` and ``test_session`` (and ``correct_session`` for supervised
    correction), or the options the command takes.

    >>> import tempfile, pathlib, tacticli as tl
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "bio.mcap"
    >>> _ = tl.simulate("biotac", out, repeats=3, sessions=2, seed=0)
    >>> res = tl.replay_identify(tl.encode_trials(out, "biotac"), n_seeds=1,
    ...                          train_session="day1", test_session="day2")
    >>> sorted(res.policies)
    ['bayes', 'random']
    """
    from tacticli.replay import replay_identify as _replay

    return _replay(table, policies, n_seeds, **options)


def _pandas() -> Any:
    try:
        import pandas as pd
    except ImportError as exc:  # pandas is optional: tables are Parquet for everyone else
        from tacticli.errors import InputError

        raise InputError("to_pandas needs pandas: pip install pandas") from exc
    return pd


__all__ = [
    "Session",
    "classify",
    "encode_trials",
    "fit_beliefs",
    "open_session",
    "rank",
    "read_table",
    "replay_coopt",
    "replay_identify",
    "simulate",
    "write_table",
]
