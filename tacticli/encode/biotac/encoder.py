"""The BioTac encoder (:class:`BioTacFeatures`): per trial the features the module docstring of
:mod:`tacticli.encode.biotac` defines."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np
from scipy.signal import welch

from tacticli.encode.base import Params, check_data, rows_of
from tacticli.encode.biotac.names import (
    DEFAULT_FEATURES,
    DEFAULT_ONSET,
    FEATURES,
    NEEDS,
    QUANTISATION_VAR,
    RICH,
    VIBRATION,
)
from tacticli.encode.biotac.signals import (
    FingerSignals,
    _pac_hz,
    band_power,
    bandpass,
    channels_of,
    contact_onset,
    displacement_mm,
    finger_signals,
    force_n,
    groups_of,
    window_mean,
)
from tacticli.errors import InputError, NotFittedError
from tacticli.features import FeatureTable, concat_features
from tacticli.records import (
    BIOTAC_CHANNELS,
    BIOTAC_N_ELECTRODES,
    BIOTAC_SP_N_ELECTRODES,
    Trial,
)


class BioTacFeatures(Params):
    """Xu's compliance/texture/thermal and richer BioTac features per trial (module docstring).

    ``fit(trials)`` fixes each pair's feature list (``features_``: pair -> column names);
    ``transform(trials)`` returns a FeatureTable. Nothing is learned from the values, so a saved
    encoder encodes new trials identically.
    """

    kind: ClassVar[str] = "biotac"

    def __init__(
        self,
        features: str | Sequence[str] | None = None,
        electrodes: str | Sequence[int] = (18,),
        onset: str | None = None,
        onset_threshold: float = 10.0,
        baseline_s: float = 0.1,
        compliance_s: float = 4.0,
        thermal_s: float = 15.0,
        avg_s: float = 0.5,
        ref_s: float = 0.05,
        texture_span: Sequence[float] = (0.25, 0.75),
        band: Sequence[float] = (20.0, 500.0),
        bands: Sequence[Sequence[float]] = (
            (20.0, 50.0),
            (50.0, 100.0),
            (100.0, 200.0),
            (200.0, 500.0),
        ),
        filter_order: int = 4,
        fingers: str = "mean",
        min_cycles: float = 2.0,
    ):
        self.features = features
        self.electrodes = electrodes
        self.onset = onset
        self.onset_threshold = onset_threshold
        self.baseline_s = baseline_s
        self.compliance_s = compliance_s
        self.thermal_s = thermal_s
        self.avg_s = avg_s
        self.ref_s = ref_s
        self.texture_span = texture_span
        self.band = band
        self.bands = bands
        self.filter_order = filter_order
        self.fingers = fingers
        self.min_cycles = min_cycles

    # ------------------------------------------------------------------ configuration
    def feature_list(self, kind: str, trial: Trial | None = None) -> tuple[str, ...]:
        """Feature groups for a movement kind (``features`` param, else the kind's default).
        ``"rich"``: every group; compliance and traction only if ``trial`` (when given) has a
        displacement / force stream."""
        if self.features is None:
            if kind not in DEFAULT_FEATURES:
                raise InputError(
                    f"no default BioTac feature for movement kind {kind!r} "
                    f"(defaults: {', '.join(f'{k}={v[0]}' for k, v in DEFAULT_FEATURES.items())}"
                    "); give features",
                    field="features",
                )
            return DEFAULT_FEATURES[kind]
        if isinstance(self.features, str) and self.features.strip() == "rich":
            extra = {"compliance", "traction"}
            have = set(BIOTAC_CHANNELS)
            if trial is not None:
                extra = {"compliance"} if displacement_mm(trial) is not None else set()
                extra |= {"traction"} if force_n(trial) is not None else set()
                keys = self._fingers(trial)
                have = {c for k in keys for c in channels_of(trial, k)}
                top = max(hi for _, hi in [*self._bands(), tuple(self.band)])
                if "pac" in have and min(_pac_hz(trial, k) for k in keys) <= 2 * top:
                    have.discard("pac")  # e.g. a Shadow hand's 2 PAC samples a frame: 200 Hz
            return tuple(
                f for f in FEATURES if (f in RICH or f in extra) and set(NEEDS.get(f, ())) <= have
            )
        feats = (
            [f.strip() for f in self.features.split(",")]
            if isinstance(self.features, str)
            else list(self.features)
        )
        bad = [f for f in feats if f not in FEATURES]
        if bad or not feats:
            raise InputError(
                f"unknown feature {bad[0] if bad else '(none)'!r}; known: rich, "
                f"{', '.join(FEATURES)}",
                field="features",
            )
        return tuple(feats)

    def _groups(self, trial: Trial) -> tuple[str, ...]:
        """The feature groups of a trial: its pair's as fitted, else from the trial itself."""
        fitted = getattr(self, "features_", {}).get(trial.pair)
        if fitted is not None:
            return groups_of(fitted, self._bands())
        return self.feature_list(trial.movement.kind, trial)

    def _electrode_index(self, n: int = BIOTAC_SP_N_ELECTRODES) -> np.ndarray:
        """0-based indices of the configured electrodes among ``n`` (19, or 24 on an SP)."""
        e = self.electrodes
        if isinstance(e, str):
            if e == "all":
                return np.arange(n)
            e = [int(x) for x in e.replace("E", "").split(",")]
        idx = np.asarray(list(e), dtype=int) - 1
        if len(idx) == 0 or idx.min() < 0 or idx.max() >= n:
            raise InputError(
                f"electrodes are numbered 1..{n}, got {list(e)}",
                field="electrodes",
            )
        return idx

    def _check_channels(self, trial: Trial, groups: Sequence[str]) -> int:
        """Refuse a feature whose BioTac channel a finger of ``trial`` lacks (one line naming
        both); returns the trial's electrode count."""
        n_el = BIOTAC_N_ELECTRODES
        for key in self._fingers(trial):
            have = channels_of(trial, key)
            for g in groups:
                lacking = [c for c in NEEDS.get(g, ()) if c not in have]
                if lacking:
                    allowed = [f for f in FEATURES if set(NEEDS.get(f, ())) <= set(have)]
                    raise InputError(
                        f"trial {trial.trial_id}: feature {g} needs {', '.join(lacking)}, which "
                        f"{key} does not have (it has {', '.join(have) or 'nothing'}); its "
                        f"channels allow {', '.join(allowed) or 'no feature'}",
                        field="features",
                    )
            if "electrodes" in have:
                n_el = trial.streams[key]["electrodes"].shape[1]
        return n_el

    def _bands(self) -> list[tuple[float, float]]:
        return [(float(lo), float(hi)) for lo, hi in self.bands]

    def column_names(
        self,
        kind: str,
        groups: Sequence[str] | None = None,
        n_electrodes: int = BIOTAC_N_ELECTRODES,
    ) -> list[str]:
        names: list[str] = []
        for f in self.feature_list(kind) if groups is None else groups:
            if f == "pac_bands":
                names += [f"band_{lo:g}_{hi:g}" for lo, hi in self._bands()]
            elif f == "electrode_deltas":
                names += [f"e{i + 1}_delta" for i in range(n_electrodes)]
            else:
                names.append(f)
        return names

    # ------------------------------------------------------------------ extraction
    def _fingers(self, trial: Trial) -> list[str]:
        keys = sorted(k for k in trial.streams if k.startswith("biotac/"))
        if not keys:
            raise InputError(
                f"trial {trial.trial_id} has no biotac/* stream "
                f"(has {', '.join(trial.streams) or 'none'})",
                field="streams",
            )
        if self.fingers in ("mean", "each"):
            return keys
        key = f"biotac/{self.fingers}"
        if key not in keys:
            raise InputError(
                f"trial {trial.trial_id} has no finger {self.fingers!r} ({', '.join(keys)})",
                field="fingers",
            )
        return [key]

    def finger_features(self, trial: Trial, key: str) -> dict[str, float]:
        """Feature values of one finger of one trial, by column name."""
        kind = trial.movement.kind
        sig = finger_signals(trial, key)
        t = sig.t_ns
        if len(t) < 2:
            raise InputError(f"trial {trial.trial_id}: {key} has {len(t)} frames", field=key)
        mode = self.onset or DEFAULT_ONSET.get(kind, "auto")
        if mode not in ("pdc", "auto", "start"):
            raise InputError(f"onset must be 'pdc', 'auto' or 'start', got {mode!r}", field="onset")
        if mode == "pdc" and "pdc" not in sig.channels:
            raise InputError(
                f"trial {trial.trial_id}: onset 'pdc' needs PDC, which {key} does not have "
                f"(it has {', '.join(sig.channels)}); use --onset start",
                field=f"{key}: pdc",
            )
        # without PDC, "auto" falls back to the first frame, as it does when PDC never rises
        i_on = (
            0
            if mode == "start" or "pdc" not in sig.channels
            else contact_onset(sig.pdc, t, self.onset_threshold, self.baseline_s)
        )
        if i_on is None:
            if mode == "pdc":
                raise InputError(
                    f"trial {trial.trial_id}: PDC never rises {self.onset_threshold:g} counts "
                    "above its baseline (no contact)",
                    field=f"{key}: pdc",
                )
            i_on = 0
        t_on, t_end = float(t[i_on]), float(t[-1])
        ref = (t_on, t_on + self.ref_s * 1e9)

        def read(at_s: float) -> tuple[float, float]:
            end = min(t_on + at_s * 1e9, t_end)
            return end - self.avg_s * 1e9, end

        out: dict[str, float] = {}
        names = self._groups(trial)
        if {"compliance", "electrodes_total", "electrode_deltas", "pdc_delta"} & set(names):
            win = read(self.compliance_s)
            dE = window_mean(t, sig.electrodes, *win) - window_mean(t, sig.electrodes, *ref)
            if "compliance" in names:
                disp = displacement_mm(trial)
                if disp is None:
                    raise InputError(
                        f"trial {trial.trial_id}: compliance needs a robot/* stream with "
                        "a disp_<unit> field",
                        field="robot/*: disp_*",
                    )
                td, d = disp
                dd = float(np.linalg.norm(window_mean(td, d, *win) - window_mean(td, d, *ref)))
                dEsum = float(np.abs(dE[self._electrode_index(len(dE))]).sum())
                out["compliance"] = float(np.log((dEsum + 1.0) / (dd + 1e-3)))
            if "electrodes_total" in names:
                out["electrodes_total"] = float(np.abs(dE).sum())
            if "electrode_deltas" in names:
                out.update({f"e{i + 1}_delta": float(v) for i, v in enumerate(dE)})
            if "pdc_delta" in names:
                base_sel = t <= t[0] + self.baseline_s * 1e9
                out["pdc_delta"] = float(
                    window_mean(t, sig.pdc, *win)[0] - np.median(sig.pdc[base_sel])
                )
        if {"thermal", "thermal_mean", "tdc_delta"} & set(names):
            win = read(self.thermal_s)
            tac_ref = float(window_mean(t, sig.tac, *ref)[0])
            if "thermal" in names:
                out["thermal"] = float(window_mean(t, sig.tac, *win)[0]) - tac_ref
            if "thermal_mean" in names:
                out["thermal_mean"] = float(window_mean(t, sig.tac, t_on, win[1])[0]) - tac_ref
            if "tdc_delta" in names:
                out["tdc_delta"] = float(
                    window_mean(t, sig.tdc, *win)[0] - window_mean(t, sig.tdc, *ref)[0]
                )
        if set(VIBRATION) & set(names):
            out.update(self._vibration(trial, key, sig, i_on, names))
        return out

    def _span(self, n: int) -> slice:
        a, b = (float(v) for v in self.texture_span)
        if not 0.0 <= a < b <= 1.0:
            raise InputError(
                f"texture_span must be 0 <= start < end <= 1, got {self.texture_span}",
                field="texture_span",
            )
        start = round(a * n)
        return slice(start, max(round(b * n), start + 1))

    def _vibration(
        self, trial: Trial, key: str, sig: FingerSignals, i_on: int, names: Sequence[str]
    ) -> dict[str, float]:
        per = len(sig.pac) // len(sig.t_ns)
        fs = sig.pac_hz
        x = sig.pac[i_on * per :]
        span = self._span(len(x))
        lo, hi = (float(v) for v in self.band)
        lows = [lo] if {"texture", "roughness", "fineness"} & set(names) else []
        lows += [a for a, _ in self._bands()] if "pac_bands" in names else []
        if lows:
            need = self.min_cycles / min(lows)
            have = (span.stop - span.start) / fs
            if have < need:
                raise InputError(
                    f"trial {trial.trial_id}: {key}: {len(x) / fs:.3f} s of contact after onset, "
                    f"its middle {have:.3f} s; the vibration features need {self.min_cycles:g} "
                    f"cycles of {min(lows):g} Hz ({need:.3f} s): too short a contact or a late "
                    "onset (leave the trial out, or lower min_cycles / the band)",
                    field=f"{key}: pac",
                )
        q = QUANTISATION_VAR / (fs / 2)  # white quantisation noise, counts² per Hz
        out: dict[str, float] = {}
        if {"texture", "roughness", "fineness"} & set(names):
            y = bandpass(x, fs, self.band, self.filter_order)[span]
            if "texture" in names:
                out["texture"] = float(np.log10(np.var(y) + q * (hi - lo)))
            if {"roughness", "fineness"} & set(names):
                f, p = welch(y, fs=fs, nperseg=min(len(y), 256))
                p = p + q
                sel = (f >= lo) & (f <= hi)
                if "roughness" in names:
                    out["roughness"] = float(np.log10(band_power(f, p, lo, hi)))
                if "fineness" in names:
                    out["fineness"] = float(np.sum(f[sel] * p[sel]) / np.sum(p[sel]))
        if "pac_bands" in names:
            for a, b in self._bands():
                yb = bandpass(x, fs, (a, b), self.filter_order)[span]
                out[f"band_{a:g}_{b:g}"] = float(np.log10(np.var(yb) + q * (b - a)))
        if "traction" in names:
            fr = force_n(trial)
            if fr is None:
                raise InputError(
                    f"trial {trial.trial_id}: traction needs a force_n (T, 3) field",
                    field="force_n",
                )
            tf, F = fr
            fspan = self._span(int(np.sum(tf >= sig.t_ns[i_on])))
            Fc = F[tf >= sig.t_ns[i_on]][fspan]
            normal = float(np.abs(Fc[:, 2]).mean()) if len(Fc) else 0.0
            if not normal > 0:
                raise InputError(
                    f"trial {trial.trial_id}: traction needs a normal force, but mean |Fz| over "
                    "the span is 0",
                    field="force_n",
                )
            out["traction"] = float(np.linalg.norm(Fc[:, :2], axis=1).mean() / normal)
        return out

    def extract(self, trial: Trial) -> np.ndarray:
        """(d,) feature values of one trial in column order (fingers combined); every value
        finite, or an error naming the trial, the feature and why."""
        groups = self._groups(trial)
        names = self.column_names(trial.movement.kind, groups, self._check_channels(trial, groups))
        keys = self._fingers(trial)
        per = [self.finger_features(trial, k) for k in keys]
        vals = np.array([[f[n] for n in names] for f in per])
        bad = np.argwhere(~np.isfinite(vals))
        if len(bad):
            k, j = bad[0]
            raise InputError(
                f"trial {trial.trial_id}: {names[j]} of {keys[k]} is {vals[k, j]} (a recorded "
                "signal holds NaN or inf)",
                field=f"{keys[k]}: {names[j]}",
            )
        if self.fingers == "each":
            return vals.reshape(-1)
        return vals.mean(axis=0)

    def _pair_names(self, trial: Trial) -> list[str]:
        groups = self._groups(trial)
        names = self.column_names(trial.movement.kind, groups, self._check_channels(trial, groups))
        if self.fingers == "each":
            return [f"{n}[{k.split('/', 1)[1]}]" for k in self._fingers(trial) for n in names]
        return names

    # ------------------------------------------------------------------ sklearn contract
    def fit(self, trials: Sequence[Trial], y: Any | None = None) -> BioTacFeatures:
        trials = check_data(trials)
        if isinstance(trials, FeatureTable):
            raise InputError("BioTac features are computed from trials, not from a features table")
        self._electrode_index()
        if hasattr(self, "features_"):
            del self.features_  # a refit decides the pairs' groups afresh
        groups: dict[str, tuple[str, ...]] = {}
        for t in trials:  # a pair keeps the groups every one of its trials supports ("rich")
            g = self.feature_list(t.movement.kind, t)
            groups[t.pair] = tuple(x for x in groups.get(t.pair, g) if x in g)
        feats: dict[str, list[str]] = {}
        for t in trials:
            n_el = self._check_channels(t, groups[t.pair])
            names = self.column_names(t.movement.kind, groups[t.pair], n_el)
            if self.fingers == "each":
                names = [f"{n}[{k.split('/', 1)[1]}]" for k in self._fingers(t) for n in names]
            if feats.setdefault(t.pair, names) != names:
                raise InputError(
                    f"pair {t.pair}: trials differ in movement kind or fingers", field="pair"
                )
        self.features_ = feats
        return self

    def transform(self, trials: Sequence[Trial], progress: Any | None = None) -> FeatureTable:
        if not hasattr(self, "features_"):
            raise NotFittedError(
                "this BioTacFeatures is not fitted yet: call fit() or load a saved encoder"
            )
        trials = check_data(trials)
        if isinstance(trials, FeatureTable):
            raise InputError("BioTac features are computed from trials, not from a features table")
        rows = rows_of(trials)
        pair = rows.pair
        names: dict[str, list[str]] = {}
        values: list[np.ndarray] = []
        for t in trials:
            nm = self.features_.get(t.pair) or self._pair_names(t)
            if names.setdefault(t.pair, nm) != self._pair_names(t):
                raise InputError(
                    f"trial {t.trial_id}: pair {t.pair} encodes as {names[t.pair]}", field="pair"
                )
            values.append(self.extract(t))
            if progress is not None:
                progress(1)
        blocks = {
            p: np.vstack([v for v, q in zip(values, pair, strict=True) if q == p]) for p in names
        }
        return rows.table(concat_features(blocks, pair), names, self.to_dict())

    def fit_transform(
        self, trials: Sequence[Trial], y: Any | None = None, **_: Any
    ) -> FeatureTable:
        trials = check_data(trials)
        return self.fit(trials).transform(trials)

    def prepare(self, trials: Sequence[Trial]) -> FeatureTable:
        """The features of every trial: nothing is learned from values, so evaluation splits
        can share them (``tacticli.evaluate``)."""
        return self.fit_transform(trials)

    def to_dict(self) -> dict[str, Any]:
        if not hasattr(self, "features_"):
            raise NotFittedError("this BioTacFeatures is not fitted yet")
        params = self.get_params()
        params["texture_span"] = list(params["texture_span"])
        params["band"] = list(params["band"])
        params["bands"] = [list(b) for b in params["bands"]]
        if not isinstance(params["electrodes"], str):
            params["electrodes"] = [int(e) for e in params["electrodes"]]
        if params["features"] is not None and not isinstance(params["features"], str):
            params["features"] = list(params["features"])
        return {
            "kind": self.kind,
            "params": params,
            "pairs": {p: list(v) for p, v in self.features_.items()},
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> BioTacFeatures:
        p = dict(d.get("params", {}))
        for key in ("texture_span", "band"):
            if key in p:
                p[key] = tuple(p[key])
        if "bands" in p:
            p["bands"] = tuple(tuple(b) for b in p["bands"])
        if isinstance(p.get("electrodes"), list):
            p["electrodes"] = tuple(p["electrodes"])
        enc = cls(**p)
        enc.features_ = {k: list(v) for k, v in dict(d.get("pairs", {})).items()}
        return enc
