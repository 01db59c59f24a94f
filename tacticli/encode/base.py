"""Shared machinery of the per-pair encoders: trial frames, alignment, the fitted affine maps.

Every per-pair encoder here (PCA, LDA, standardisation) is an affine map once fitted:
``z = x @ matrix + bias``. It is fitted with scikit-learn (PCA: its exact computation in numpy,
see ``pca``) and stored as that map, read back from the fitted scikit-learn transformer by
probing it with the origin and the unit vectors, so a saved encoder is plain JSON that any
version can apply exactly the same way.

The encoders follow scikit-learn's estimator contract (:class:`Params`: ``__init__`` stores the
parameters, ``get_params``/``set_params``, so ``sklearn.base.clone`` works) without inheriting
from ``sklearn.base``, whose import alone (scipy.stats, pandas) costs ``encode pca`` about a
second; scikit-learn is imported only by the encoders that fit with it, when they fit.

Input is either trials (``Sequence[Trial]``: the pair's frames, baseline-subtracted and
flattened) or a :class:`~tacticli.features.FeatureTable` (the pair's feature columns).

Trials of one pair may differ in length. ``length="truncate"`` (default): the common length is
the shortest training trial; longer trials are cut to it and shorter ones (only possible at
``transform``) hold their last frame. ``length="resample"``: every trial is linearly resampled
over its own frames to the median training length. An int fixes the length.
"""

from __future__ import annotations

import inspect
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from threadpoolctl import threadpool_limits

from tacticli.errors import InputError, NotFittedError
from tacticli.features import META_COLUMNS, FeatureTable, concat_features
from tacticli.records import Trial

Data = Sequence[Trial] | FeatureTable


# ------------------------------------------------------------------------------------- frames
def trial_frames(trial: Trial, stream: str | None = None) -> np.ndarray:
    """(T, C) float frames of a trial's sensor.

    CySkin: ``taxels`` of every ``cyskin/*`` module side by side (sorted by module); BioTac:
    ``electrodes`` of every finger side by side. ``stream`` picks one stream key instead.
    """
    if stream is not None:
        if stream not in trial.streams:
            raise InputError(
                f"trial {trial.trial_id} has no stream {stream!r} (has {', '.join(trial.streams)})",
                field=stream,
            )
        keys = [stream]
    else:
        keys = sorted(k for k in trial.streams if k.startswith(("cyskin/", "biotac/")))
        if not keys:
            raise InputError(
                f"trial {trial.trial_id} has no cyskin/* or biotac/* stream "
                f"(has {', '.join(trial.streams) or 'none'})",
                field="streams",
            )
    blocks = []
    for k in keys:
        s = trial.streams[k]
        name = (
            "taxels" if "taxels" in s.fields else "electrodes" if "electrodes" in s.fields else None
        )
        if name is None:
            raise InputError(
                f"trial {trial.trial_id}: stream {k} has neither taxels nor electrodes", field=k
            )
        a = np.asarray(s.fields[name], dtype=float)
        blocks.append(a.reshape(len(a), -1))
    n = min(len(b) for b in blocks)
    if n == 0:
        raise InputError(f"trial {trial.trial_id} has no frames", field=keys[0])
    return np.hstack([b[:n] for b in blocks])


def common_length(lengths: Sequence[int], length: str | int) -> int:
    """The common number of frames of a pair from its training trials' lengths."""
    if isinstance(length, int | np.integer) and not isinstance(length, bool):
        if length < 1:
            raise InputError("length must be a positive number of frames", field="length")
        return int(length)
    if length == "truncate":
        return int(min(lengths))
    if length == "resample":
        return int(np.median(lengths))
    raise InputError(
        f"length must be 'truncate', 'resample' or an int, got {length!r}", field="length"
    )


def align_frames(
    frames: Sequence[np.ndarray], n_frames: int, length: str | int = "truncate"
) -> np.ndarray:
    """(N, n_frames, C): each (T_i, C) trial cut, edge-padded or (``resample``) interpolated."""
    if all(len(f) == n_frames for f in frames) or (
        length != "resample" and all(len(f) >= n_frames for f in frames)
    ):
        return np.stack([f[:n_frames] for f in frames]).astype(float, copy=False)
    out = np.empty((len(frames), n_frames, frames[0].shape[1]))
    for i, f in enumerate(frames):
        if length == "resample" and len(f) != n_frames:
            src = np.linspace(0.0, 1.0, len(f)) if len(f) > 1 else np.zeros(1)
            dst = np.linspace(0.0, 1.0, n_frames)
            out[i] = np.stack([np.interp(dst, src, f[:, c]) for c in range(f.shape[1])], axis=1)
        elif len(f) >= n_frames:
            out[i] = f[:n_frames]
        else:
            out[i, : len(f)] = f
            out[i, len(f) :] = f[-1]
    return out


def flatten_trials(
    frames: Sequence[np.ndarray],
    n_frames: int,
    baseline: str = "first",
    length: str | int = "truncate",
) -> np.ndarray:
    """(N, n_frames*C) rows: each trial minus its first frame (``baseline="first"``), flattened
    frame after frame (Scimeca's D-dimensional tactile image sequence)."""
    if baseline not in ("first", "none"):
        raise InputError(f"baseline must be 'first' or 'none', got {baseline!r}", field="baseline")
    A = align_frames(frames, n_frames, length)
    if baseline == "first":
        A = A - A[:, :1, :]
    return A.reshape(len(A), -1)


# --------------------------------------------------------------------------------- affine maps
def affine_of(transformer: Any, n_features: int) -> tuple[np.ndarray, np.ndarray]:
    """(matrix (D, k), bias (k,)) of a fitted affine scikit-learn transformer, by probing it."""
    probe = np.vstack([np.zeros(n_features), np.eye(n_features)])
    out = np.asarray(transformer.transform(probe), dtype=float)
    bias = out[0]
    return out[1:] - bias, bias


@dataclass(frozen=True)
class PairMap:
    """A fitted pair: ``z = x @ matrix + bias`` with x (D,) the flattened frames or features.

    ``n_frames`` and ``n_channels`` are set when the input was trials (x has n_frames*n_channels
    values); ``info`` holds what the fit learned worth reporting (explained variance, ...).
    """

    matrix: np.ndarray
    bias: np.ndarray
    n_frames: int | None = None
    n_channels: int | None = None
    n_train: int = 0
    info: Mapping[str, Any] = field(default_factory=dict)

    def apply(self, X: np.ndarray) -> np.ndarray:
        if X.shape[1] != self.matrix.shape[0]:
            raise InputError(f"expected {self.matrix.shape[0]} values per trial, got {X.shape[1]}")
        return X @ self.matrix + self.bias

    def to_dict(self) -> dict[str, Any]:
        return {
            "matrix": self.matrix.tolist(),
            "bias": self.bias.tolist(),
            "n_frames": self.n_frames,
            "n_channels": self.n_channels,
            "n_train": self.n_train,
            "info": dict(self.info),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> PairMap:
        m = np.asarray(d["matrix"], dtype=float)
        return cls(
            matrix=m.reshape(-1, len(d["bias"])),
            bias=np.asarray(d["bias"], dtype=float),
            n_frames=d.get("n_frames"),
            n_channels=d.get("n_channels"),
            n_train=int(d.get("n_train", 0)),
            info=dict(d.get("info", {})),
        )


# ------------------------------------------------------------------------------------- rows
@dataclass(frozen=True)
class Rows:
    """The per-trial columns of a features table, gathered from trials or a table."""

    trial_id: list[str]
    object: list[str]
    movement: list[str]
    morphology: list[str]
    session: list[str]
    duration_s: list[float]
    sensor: list[str]
    labels: dict[str, list[str]]
    # each trial's movement as canonical JSON (kind and parameters); None for a table's rows
    movement_specs: list[str] | None = None

    @property
    def pair(self) -> np.ndarray:
        return np.array(
            [f"{m}@{h}" for m, h in zip(self.movement, self.morphology, strict=True)], dtype=object
        )

    def table(
        self,
        X: np.ndarray,
        feature_names: Mapping[str, Sequence[str]],
        encoder: Mapping[str, Any] | None,
    ) -> FeatureTable:
        return FeatureTable(
            trial_id=self.trial_id,
            object=self.object,
            movement=self.movement,
            morphology=self.morphology,
            X=X,
            labels=self.labels,
            session=self.session,
            duration_s=self.duration_s,
            sensor=self.sensor,
            feature_names=feature_names,
            encoder=encoder,
        )


@dataclass(frozen=True)
class Prepared:
    """Trials with their frames extracted once (``PairEncoder.prepare``), for repeated fits
    over subsets (evaluation splits). ``frames[i]`` is (T_i, C) of row i."""

    rows: Rows
    frames: tuple[np.ndarray, ...]

    def __len__(self) -> int:
        return len(self.frames)

    def take(self, idx: Sequence[int] | np.ndarray) -> Prepared:
        idx = [int(i) for i in idx]
        r = self.rows
        pick = lambda v: [v[i] for i in idx]  # noqa: E731
        return Prepared(
            Rows(
                pick(r.trial_id),
                pick(r.object),
                pick(r.movement),
                pick(r.morphology),
                pick(r.session),
                pick(r.duration_s),
                pick(r.sensor),
                {k: pick(v) for k, v in r.labels.items()},
                None if r.movement_specs is None else pick(r.movement_specs),
            ),
            tuple(self.frames[i] for i in idx),
        )


def rows_of(data: Data | Prepared) -> Rows:
    if isinstance(data, Prepared):
        return data.rows
    if isinstance(data, FeatureTable):
        return Rows(
            trial_id=data.trial_id.tolist(),
            object=data.object.tolist(),
            movement=data.movement.tolist(),
            morphology=data.morphology.tolist(),
            session=data.session.tolist(),
            duration_s=data.duration_s.tolist(),
            sensor=data.sensor.tolist(),
            labels={k: v.tolist() for k, v in data.labels.items()},
        )
    # a label named like a table column (scimeca and PHAC repeat ``object``) is not a task
    tasks = sorted({k for t in data for k in t.labels} - set(META_COLUMNS))
    return Rows(
        trial_id=[t.trial_id for t in data],
        object=[t.object for t in data],
        movement=[t.movement.id for t in data],
        morphology=[t.morphology.id for t in data],
        session=[t.session for t in data],
        duration_s=[float(t.movement.duration_s) for t in data],
        sensor=[t.sensor for t in data],
        labels={k: [t.labels.get(k, "") for t in data] for k in tasks},
        movement_specs=[movement_spec(t) for t in data],
    )


def movement_spec(trial: Trial) -> str:
    """A trial's movement as canonical JSON: two trials with one movement id but different
    specs are different actions (Scimeca's two sessions reuse a0..a8 for other frequencies)."""
    m = trial.movement
    return json.dumps({"kind": m.kind, "params": dict(m.params)}, sort_keys=True)


def _specs_by_pair(pair: np.ndarray, specs: list[str]) -> dict[str, list[str]]:
    out: dict[str, set[str]] = {}
    for p, spec in zip(pair.tolist(), specs, strict=True):
        out.setdefault(p, set()).add(spec)
    return {p: sorted(v) for p, v in out.items()}


def check_data(data: Any) -> Data:
    if isinstance(data, FeatureTable | Prepared):
        return data
    data = list(data)
    if not data:
        raise InputError("no trials to encode")
    if not all(isinstance(t, Trial) for t in data):
        raise InputError("expected trials (tacticli.records.Trial) or a FeatureTable")
    return data


def labels_for(data: Data, task: str | None, y: Any | None) -> np.ndarray | None:
    """(N,) class labels from ``y`` or from the trials' / table's ``task`` labels; the task
    ``object`` is each trial's object unless a label says otherwise."""
    n = len(data)
    if y is not None:
        y = np.asarray(y, dtype=object)
        if y.shape != (n,):
            raise InputError(
                f"y must have one label per trial ({n}), got shape {y.shape}", field="y"
            )
        return y
    if task is None:
        return None
    rows = rows_of(data)
    lab = rows.labels.get(task)
    if lab is None and task == "object":  # identification: the classes are the objects
        lab = rows.object
    if lab is None:
        raise InputError(f"no trial has a label for task {task!r}", field="task")
    return np.asarray(lab, dtype=object)


# ------------------------------------------------------------------------------------ encoder
class Params:
    """scikit-learn's parameter contract: the ``__init__`` arguments, stored under their own
    names, are the parameters (``get_params`` lists them sorted by name, as scikit-learn does)."""

    @classmethod
    def _param_names(cls) -> list[str]:
        sig = inspect.signature(cls.__init__)
        return sorted(
            p.name
            for p in sig.parameters.values()
            if p.name != "self" and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)
        )

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        return {name: getattr(self, name) for name in self._param_names()}

    def set_params(self, **params: Any) -> Params:
        valid = self._param_names()
        for name, value in params.items():
            if name not in valid:
                raise InputError(
                    f"{type(self).__name__} has no parameter {name!r} (has {', '.join(valid)})",
                    field=name,
                )
            setattr(self, name, value)
        return self

    def __repr__(self) -> str:
        defaults = {
            p.name: p.default for p in inspect.signature(type(self).__init__).parameters.values()
        }
        changed = [
            f"{k}={v!r}"
            for k, v in self.get_params().items()
            if not (k in defaults and _same(defaults[k], v))
        ]
        return f"{type(self).__name__}({', '.join(changed)})"


def _same(a: Any, b: Any) -> bool:
    try:
        return bool(a == b)
    except Exception:  # arrays and other values without a plain truth value
        return a is b


class PairEncoder(Params):
    """One affine map per (movement, morphology) pair; subclasses say how to fit one.

    ``fit(data, y=None)`` with ``data`` trials or a FeatureTable returns self;
    ``transform(data)`` returns a FeatureTable with this encoder attached (``to_dict()``).
    Learned: ``maps_`` (pair -> PairMap), ``input_`` ("trials" | "table"), ``fit_trial_ids_``,
    ``movements_`` (pair -> the movement specs it was fit on; new trials must match one).
    """

    kind: ClassVar[str] = ""
    supervised: ClassVar[bool] = False
    prefix: ClassVar[str] = "f"
    # set by subclasses' __init__ (scikit-learn: constructor params only)
    baseline: str
    length: str | int
    stream: str | None
    task: str | None

    def _fit_pair(
        self, X: np.ndarray, y: np.ndarray | None, pair: str
    ) -> tuple[Any, dict[str, Any]]:
        """Fit one pair on X (N, D): return the fitted scikit-learn transformer (its affine map is
        read by probing) or an already computed ``(matrix, bias)``, and the info to keep."""
        raise NotImplementedError

    def _names(self, pair: str, k: int, source: FeatureTable | None) -> list[str]:
        return [f"{self.prefix}{i + 1}" for i in range(k)]

    # -- inputs
    def _pair_matrix(
        self, data: Data, idx: np.ndarray, pair: str, n_frames: int | None
    ) -> tuple[np.ndarray, int | None, int | None]:
        if isinstance(data, FeatureTable):
            return (
                data.X_for(pair)[np.searchsorted(data.indices(pair), idx)],
                None,
                None,
            )
        if isinstance(data, Prepared):
            frames = [data.frames[i] for i in idx]
        else:
            frames = [trial_frames(data[i], self.stream) for i in idx]
        channels = {f.shape[1] for f in frames}
        if len(channels) > 1:
            raise InputError(
                f"pair {pair}: trials have different channel counts {sorted(channels)}",
                field="streams",
            )
        if n_frames is None:
            n_frames = common_length([len(f) for f in frames], self.length)
        return (
            flatten_trials(frames, n_frames, self.baseline, self.length),
            n_frames,
            channels.pop(),
        )

    def prepare(self, trials: Sequence[Trial]) -> Prepared:
        """Extract every trial's frames once; ``fit``/``transform`` accept the result."""
        trials = list(trials)
        return Prepared(rows_of(trials), tuple(trial_frames(t, self.stream) for t in trials))

    def fit(self, data: Data, y: Any | None = None) -> PairEncoder:
        data = check_data(data)
        labels = labels_for(data, getattr(self, "task", None), y)
        if self.supervised and labels is None:
            raise InputError(
                f"{self.kind} is supervised: give a task (labels to separate)", field="task"
            )
        pair = rows_of(data).pair
        maps: dict[str, PairMap] = {}
        with threadpool_limits(limits=1, user_api="blas"):
            self._fit_pairs(data, labels, pair, maps)
        self.maps_ = maps
        specs = rows_of(data).movement_specs
        self.movements_ = {} if specs is None else _specs_by_pair(pair, specs)
        self.input_ = "table" if isinstance(data, FeatureTable) else "trials"  # Prepared = trials
        self.fit_trial_ids_ = rows_of(data).trial_id
        self.source_names_ = dict(data.feature_names) if isinstance(data, FeatureTable) else {}
        return self

    def _fit_pairs(
        self, data: Data, labels: np.ndarray | None, pair: np.ndarray, maps: dict[str, PairMap]
    ) -> None:
        # One small fit per pair: a multi-threaded BLAS only adds overhead here, and on a busy
        # machine its spinning threads made an SVD 40x slower (measured: 360 ms vs 9 ms).
        for p in sorted(set(pair.tolist())):
            idx = np.flatnonzero(pair == p)
            yp = None
            if labels is not None:
                keep = np.array([bool(v) for v in labels[idx]])
                if self.supervised:
                    idx = idx[keep]
                yp = labels[idx]
                if self.supervised and len(set(yp.tolist())) < 2:
                    raise InputError(
                        f"pair {p}: {self.kind} needs trials of at least 2 classes "
                        f"of {self.task!r}",
                        field="task",
                    )
            X, n_frames, n_channels = self._pair_matrix(data, idx, p, None)
            model, info = self._fit_pair(X, yp, p)
            matrix, bias = model if isinstance(model, tuple) else affine_of(model, X.shape[1])
            maps[p] = PairMap(matrix, bias, n_frames, n_channels, len(idx), info)

    def _check_fitted(self) -> None:
        if not hasattr(self, "maps_"):
            raise NotFittedError(
                f"this {type(self).__name__} is not fitted yet: call fit() or load a saved encoder"
            )

    def transform(self, data: Data) -> FeatureTable:
        self._check_fitted()
        data = check_data(data)
        is_table = isinstance(data, FeatureTable)
        if is_table != (self.input_ == "table"):
            raise InputError(
                f"this encoder was fit on {self.input_}; give it {self.input_}, not "
                f"{'a features table' if is_table else 'trials'}"
            )
        rows = rows_of(data)
        pair = rows.pair
        blocks: dict[str, np.ndarray] = {}
        names: dict[str, list[str]] = {}
        for p in sorted(set(pair.tolist())):
            if p not in self.maps_:
                raise InputError(
                    f"pair {p} was not among the pairs this encoder was fit on "
                    f"({', '.join(self.maps_)})",
                    field="pair",
                )
            m = self.maps_[p]
            self._check_movement(p, rows, pair)
            X, _, n_channels = self._pair_matrix(data, np.flatnonzero(pair == p), p, m.n_frames)
            if m.n_channels is not None and n_channels != m.n_channels:
                raise InputError(
                    f"pair {p}: trials have {n_channels} channels, "
                    f"the encoder expects {m.n_channels}"
                )
            blocks[p] = m.apply(X)
            names[p] = self._names(p, blocks[p].shape[1], data if is_table else None)
        return rows.table(concat_features(blocks, pair), names, self.to_dict())

    def _check_movement(self, p: str, rows: Rows, pair: np.ndarray) -> None:
        known = self.movements_.get(p)
        if not known or rows.movement_specs is None:
            return  # fitted on a table, or saved before movements were recorded
        new = sorted({s for s, q in zip(rows.movement_specs, pair, strict=True) if q == p})
        other = [s for s in new if s not in known]
        if other:
            raise InputError(
                f"pair {p}: these trials move as {other[0]}, but the encoder was fit on "
                f"{known[0]}: one movement id for two different actions (another session's "
                "action set?); encode and fit these trials on their own",
                field="movement",
            )

    def fit_transform(self, data: Data, y: Any | None = None, **_: Any) -> FeatureTable:
        data = check_data(data)
        return self.fit(data, y).transform(data)

    # -- persistence
    def to_dict(self) -> dict[str, Any]:
        self._check_fitted()
        return {
            "kind": self.kind,
            "params": self.get_params(),
            "input": self.input_,
            "fit_trial_ids": list(self.fit_trial_ids_),
            "source_names": {k: list(v) for k, v in self.source_names_.items()},
            "movements": {p: list(v) for p, v in self.movements_.items()},
            "pairs": {p: m.to_dict() for p, m in self.maps_.items()},
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> PairEncoder:
        enc = cls(**dict(d.get("params", {})))
        enc.maps_ = {p: PairMap.from_dict(m) for p, m in dict(d["pairs"]).items()}
        enc.input_ = str(d.get("input", "trials"))
        enc.fit_trial_ids_ = list(d.get("fit_trial_ids", []))
        enc.source_names_ = {k: list(v) for k, v in dict(d.get("source_names", {})).items()}
        enc.movements_ = {k: list(v) for k, v in dict(d.get("movements", {})).items()}
        return enc
