"""A simulated CySkin rig after Scimeca, Maiolino & Iida 2020: 7 taxels under swappable filters.

A UR5 drives a probe, with a 7-taxel CySkin patch (4 mm taxels, 7 mm hex pitch) behind a soft
filter, down onto an object until a taxel crosses its contact threshold, then runs a 2 s
sinusoidal touch. The patch reports 16-bit capacitance at 50 Hz: 100 raw frames per touch,
sensor baseline included (encoders subtract the first frame, as the paper does).

Actions follow the authors' rig code (``-alpha eta sin(eta t)`` velocity per axis) with the
parameter names of ``tacticli.importers.scimeca``: ``Ax, Ay, Az`` are amplitudes in mm and
``wx, wy, wz`` angular frequencies in rad/s, the probe travelling ``A (cos(w t) - 1)`` on each
axis (z downward, into the object). The paper's Table I and the published ``experiment_info``
swap the names; its grid is ``Ax, Ay in {-2.5, 0, 2.5}`` mm, ``Az = 1`` mm, ``wx = wy = 3``,
``wz = 1`` rad/s: a rub up to 5 mm sideways while pressing 1.4 mm deeper over the 2 s. Movement
ids are ``a0`` ... ``a8`` (position in the grid, ``Ax`` fastest), as the importer names them, so
the pair ``a4@3mm`` means the same in simulated and real sessions.

What the model captures, in the terms the classifier sees (frames minus the first frame):
- stiffness: the filter and object compress in series, so a hard object loads the dielectric
  more for the same probe travel (``k_obj / (k_obj + k_filter)``);
- geometry: a domed round top loads the centre taxel first and releases the ring smoothly; a flat
  square top loads all taxels alike and drops a taxel sharply when lateral motion carries it past
  an edge, breaking the symmetry of the pattern;
- texture: the flat layer bridges the protrusions and averages them out; cones interlock with the
  object's protrusions and climb over them under lateral motion, a periodic extra compression
  largest when cone height matches protrusion height (3 mm), absent without lateral motion;
- noise: converter noise, per-touch gain and placement scatter, slow creep of the silicone, slow
  baseline drift within a touch and across the session, per-filter preload offsets.
Magnitudes were set against the published recordings (see tests and the issue note).
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

from tacticli.errors import InputError
from tacticli.records import CYSKIN_FRAME_HZ, Movement, Stream, Trial
from tacticli.sim.objects import (
    SCIMECA2020_MORPHOLOGIES,
    SCIMECA2020_OBJECTS,
    CySkinObject,
    FilterMorphology,
    parse_morphology,
)
from tacticli.sim.seeding import keyed_rng, seed_of

N_TAXELS = 7
TAXEL_PITCH_MM = 7.0
TAXEL_DIAMETER_MM = 4.0
TOUCH_S = 2.0
FRAME_NS = round(1e9 / CYSKIN_FRAME_HZ)
ADC_MAX = 65535
#: 2020-01-01T00:00:00Z: simulated sessions start at fixed times so files are reproducible.
DEFAULT_START_NS = 1_577_836_800 * 10**9

#: Taxel centres (mm): index 0 in the middle, 1..6 around it every 60 degrees.
TAXEL_XY_MM: np.ndarray = np.vstack(
    [
        [0.0, 0.0],
        TAXEL_PITCH_MM
        * np.column_stack([np.cos(np.arange(6) * np.pi / 3), np.sin(np.arange(6) * np.pi / 3)]),
    ]
)

_RADIAL = TAXEL_XY_MM / np.maximum(np.linalg.norm(TAXEL_XY_MM, axis=1, keepdims=True), 1e-9)
_Z_GRID = np.arange(0.0, 3.0, 0.05)

DEFAULT_AX = (-2.5, 0.0, 2.5)
DEFAULT_AY = (-2.5, 0.0, 2.5)
SINUSOID_KEYS = ("Ax", "Ay", "Az", "wx", "wy", "wz")
# the rig's reach: beyond these the simulated capacitance leaves the sensor's 16-bit range
MAX_AMPLITUDE_MM = 50.0
MAX_RAD_S = 100.0


# ---------------------------------------------------------------------------------------------
# actions
# ---------------------------------------------------------------------------------------------
def sinusoid_movement(
    id: str,
    Ax: float = 0.0,
    Ay: float = 0.0,
    Az: float = 1.0,
    wx: float = 3.0,
    wy: float = 3.0,
    wz: float = 1.0,
    duration_s: float = TOUCH_S,
) -> Movement:
    """One sinusoidal touch: amplitudes ``A*`` in mm, angular frequencies ``w*`` in rad/s."""
    p = {
        k: round(float(v), 9) for k, v in zip(SINUSOID_KEYS, (Ax, Ay, Az, wx, wy, wz), strict=True)
    }
    for k, v in p.items():
        if not np.isfinite(v):
            raise InputError(f"expected a finite number, got {v}", field=k)
        if k.startswith("w") and not 0 <= v <= MAX_RAD_S:
            raise InputError(
                f"expected an angular frequency in [0, {MAX_RAD_S:g}] rad/s, got {v:g}", field=k
            )
        if k.startswith("A") and not abs(v) <= MAX_AMPLITUDE_MM:
            raise InputError(
                f"expected an amplitude within ±{MAX_AMPLITUDE_MM:g} mm, got {v:g}", field=k
            )
    if duration_s <= 0:
        raise InputError(f"expected a positive duration, got {duration_s:g}", field="duration_s")
    return Movement(id=id, kind="sinusoid", params=p, duration_s=duration_s)


def sinusoid_grid(
    Ax: Sequence[float] = DEFAULT_AX,
    Ay: Sequence[float] = DEFAULT_AY,
    Az: Sequence[float] = (1.0,),
    wx: Sequence[float] = (3.0,),
    wy: Sequence[float] = (3.0,),
    wz: Sequence[float] = (1.0,),
) -> tuple[Movement, ...]:
    """Every combination, ids ``a0``, ``a1``, ... with ``Ax`` varying fastest (paper order)."""
    for name, values in (("Ax", Ax), ("Ay", Ay), ("Az", Az), ("wx", wx), ("wy", wy), ("wz", wz)):
        if len(values) == 0:
            raise InputError("expected at least one value", field=name)
    combos = [
        (ax, ay, az, fx, fy, fz)
        for fz, fy, fx, az, ay, ax in itertools.product(wz, wy, wx, Az, Ay, Ax)
    ]
    out = [sinusoid_movement(f"a{k}", *c) for k, c in enumerate(combos)]
    params = [tuple(m.params.values()) for m in out]
    if len(set(params)) != len(params):
        raise InputError("the grid repeats an action", field="grid")
    return tuple(out)


def probe_path_mm(
    movement: Movement, t_s: np.ndarray, speed: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(T, 3) probe travel since contact (lateral x, y, indentation depth z) in mm, and its
    (T, 3) velocity in mm/s. ``speed`` (3,) scales each axis' angular frequency (tracking scatter).
    """
    p = movement.params
    amp = np.array([p.get("Ax", 0.0), p.get("Ay", 0.0), p.get("Az", 0.0)], float)
    w = np.array([p.get("wx", 0.0), p.get("wy", 0.0), p.get("wz", 0.0)], float)
    if speed is not None:
        w = w * speed
    phase = np.outer(t_s, w)
    sign = np.array([1.0, 1.0, -1.0])  # downward travel = deeper indentation
    return sign * amp * (np.cos(phase) - 1.0), -sign * amp * w * np.sin(phase)


# ---------------------------------------------------------------------------------------------
# physics
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FilterPhysics:
    """Mechanical behaviour of a filter, interpolated over cone height (0, 3, 5 mm measured)."""

    gain_counts_mm: float  # capacitance change per mm of dielectric compression
    stiffness: float  # relative to the soft objects' rubber
    spread_mm: float  # radius over which a taxel integrates load (taxel + load spreading)
    shear: float  # cone bending under lateral drag, mm of equivalent compression
    creep: float  # extra slow compression of the silicone, fraction
    climb_mm: float  # climb over matching protrusions at resonance
    preload_counts: tuple[float, float]  # mean, sd of the mounting preload per taxel


_CONES = np.array([0.0, 3.0, 5.0])
_TABLE = {
    "gain_counts_mm": [140.0, 43.0, 19.0],
    "stiffness": [1.0, 0.45, 0.25],
    "spread_mm": [3.2, 2.2, 2.0],
    "shear": [0.02, 0.10, 0.18],
    "creep": [0.08, 0.15, 0.25],
    "climb_mm": [0.0, 1.0, 0.9],
}
_PRELOAD = {"mean": [60.0, 30.0, 10.0], "sd": [30.0, 12.0, 35.0]}


def filter_physics(m: FilterMorphology) -> FilterPhysics:
    return _filter_physics(float(m.cone_mm))


@functools.lru_cache(maxsize=64)
def _filter_physics(c: float) -> FilterPhysics:
    vals = {k: float(np.interp(c, _CONES, v)) for k, v in _TABLE.items()}
    if c <= 0:
        vals["climb_mm"] = 0.0
    return FilterPhysics(
        **vals,
        preload_counts=(
            float(np.interp(c, _CONES, _PRELOAD["mean"])),
            float(np.interp(c, _CONES, _PRELOAD["sd"])),
        ),
    )


def surface_height_mm(obj: CySkinObject, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Height of the object's top (0 at its highest point) at points ``x``, ``y`` in mm.

    Edged: a flat 20 x 20 mm square whose sides fall away steeply. Round: a 20 mm disc, gently
    domed (100 mm radius), whose rim rounds off from 7.5 mm out: contact fades instead of
    breaking off.
    """
    half = 10.0
    if obj.geometry == "edged":
        return -4.0 * np.maximum(np.maximum(np.abs(x), np.abs(y)) - half, 0.0)
    r2 = x * x + y * y
    rim = np.maximum(np.sqrt(r2) - 7.5, 0.0)  # a rounded rim, 5 mm radius, from r = 7.5 mm
    return -r2 / (2 * 100.0) - rim * rim / (2 * 5.0)


@functools.lru_cache(maxsize=64)
def _disk_samples(radius: float) -> np.ndarray:
    """19 points covering a disk (centre, 6 at r/2, 12 at r): the area a taxel integrates."""
    a6 = np.arange(6) * np.pi / 3
    a12 = np.arange(12) * np.pi / 6
    pts = [np.zeros((1, 2))]
    pts.append(0.5 * radius * np.column_stack([np.cos(a6), np.sin(a6)]))
    pts.append(radius * np.column_stack([np.cos(a12), np.sin(a12)]))
    return np.vstack(pts)


@dataclass(frozen=True)
class CySkinRig:
    """Sensor and robot imperfections (counts, mm, relative units)."""

    baseline_counts: float = 30000.0  # raw CDC value at rest
    baseline_sd: float = 1500.0  # taxel-to-taxel spread of that baseline
    taxel_gain_sd: float = 0.10  # manufacturing spread of taxel sensitivity
    noise_counts: float = 1.5  # converter noise per frame
    gain_jitter: float = 0.07  # per touch: contact angle, force
    placement_mm: float = 0.6  # per touch: where the probe lands
    object_offset_mm: float = 0.5  # per object: error of the taught position
    speed_jitter: float = 0.02  # per touch: robot tracking of the sinusoid
    threshold_counts: float = 8.0  # contact detection (any taxel above its rest value)
    drift_counts_s: float = 1.0  # per touch: slow baseline slope, common to all taxels
    taxel_drift_counts_s: float = 0.5
    session_drift_counts: float = 0.6  # random-walk step per touch across a session
    object_tilt: float = 0.025  # per object: slope of its top (printing, shims), mm/mm
    object_stiffness_sd: float = 0.3  # per object: log-sd of its stiffness (print infill)
    object_texture_sd: float = 0.15  # per object: log-sd of how well protrusions came out


@dataclass(frozen=True)
class Specimen:
    """How one printed object departs from its design, and where the robot was taught it is."""

    offset_mm: tuple[float, float] = (0.0, 0.0)
    tilt: tuple[float, float] = (0.0, 0.0)  # slope of the top, mm per mm
    stiffness: float = 1.0  # factor on the material's stiffness
    texture: float = 1.0  # factor on how much its protrusions make cones climb

    @classmethod
    def draw(cls, rng: np.random.Generator, rig: CySkinRig) -> Specimen:
        off, tilt, ks, kt = (
            rng.standard_normal(2),
            rng.standard_normal(2),
            *rng.standard_normal(2),
        )
        return cls(
            offset_mm=tuple(rig.object_offset_mm * off),
            tilt=tuple(rig.object_tilt * tilt),
            stiffness=float(np.exp(rig.object_stiffness_sd * ks)),
            texture=float(np.exp(rig.object_texture_sd * kt)),
        )


def simulate_touch(
    obj: CySkinObject,
    movement: Movement,
    morphology: FilterMorphology,
    rng: np.random.Generator,
    *,
    rig: CySkinRig = CySkinRig(),
    specimen: Specimen = Specimen(),
    taxel_gain: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """One touch: (T, 7) capacitance change in counts (float, no baseline) and (T, 3) probe path."""
    n = max(2, round(movement.duration_s * CYSKIN_FRAME_HZ))
    t = np.arange(n) / CYSKIN_FRAME_HZ
    phys = filter_physics(morphology)
    gains = np.ones(N_TAXELS) if taxel_gain is None else taxel_gain
    offset = np.asarray(specimen.offset_mm)

    speed = 1.0 + rig.speed_jitter * rng.standard_normal(3)
    path, vel = probe_path_mm(movement, t, speed)
    landing = offset + rig.placement_mm * rng.standard_normal(2)
    pts = TAXEL_XY_MM[:, None, :] + _disk_samples(TAXEL_DIAMETER_MM / 2 + phys.spread_mm - 2.0)
    # every taxel sample over time in object coordinates: (T, 7, S), float32 for speed
    centre = (landing + path[:, :2]).astype(np.float32)
    pts32 = pts.astype(np.float32)
    x = pts32[None, :, :, 0] + centre[:, 0, None, None]
    y = pts32[None, :, :, 1] + centre[:, 1, None, None]
    tilt = np.asarray(specimen.tilt, np.float32)
    h = surface_height_mm(obj, x, y)
    h += (pts32 @ tilt)[None] + (centre @ tilt)[:, None, None]

    k_obj = (20.0 if obj.stiffness == "hard" else 1.0) * specimen.stiffness
    transfer = k_obj / (k_obj + phys.stiffness)  # share of probe travel the dielectric takes
    cones = morphology.cone_mm > 0
    rough = obj.texture == "rough" and obj.protrusion_mm > 0
    scale = phys.gain_counts_mm * transfer * gains * (1.0 + rig.gain_jitter * rng.standard_normal())
    if rough and cones:
        scale = scale * 1.08  # interlocked cones bear on protrusion flanks: stiffer contact

    # Contact detection: the probe creeps down until a taxel crosses the threshold; the load
    # grows monotonically with depth, so interpolate its inverse on a coarse grid.
    z_grid = _Z_GRID
    load0 = np.maximum(z_grid[:, None, None] + h[0][None], 0.0).mean(axis=2, dtype=float) * scale
    z0 = float(np.interp(rig.threshold_counts, load0.max(axis=1), z_grid)) + 0.02 * rng.random()

    depth = z0 + path[:, 2]
    delta = depth.astype(np.float32)[:, None, None] + h  # (T, 7, S)
    comp = np.maximum(delta, 0.0).mean(axis=2, dtype=float)
    cover = (delta > 0).mean(axis=2, dtype=float)

    lateral = path[:, :2]
    total = comp
    if rough and cones:
        lam = obj.pitch_mm
        # Resonance: climbing is largest when the cones are as tall as the protrusions.
        res = np.exp(-((morphology.cone_mm - obj.protrusion_mm) ** 2) / (2 * 1.5**2))
        phase = 2 * np.pi * (lateral + 0.05 * lam * rng.standard_normal(2)) / lam
        climb = 0.25 * (1 - np.cos(phase)).sum(axis=1)
        soft_protrusions = (1.0 if obj.stiffness == "hard" else 0.6) * specimen.texture
        total = total + phys.climb_mm * res * soft_protrusions * climb[:, None] * cover
    if phys.shear > 0:
        v = vel[:, :2]
        drag = v / np.sqrt((v**2).sum(axis=1, keepdims=True) + 1.0)
        mu = 0.5 + (0.3 if rough and cones else 0.0) + (0.1 if obj.stiffness == "soft" else 0.0)
        total = total + phys.shear * mu * (drag @ _RADIAL.T) * cover

    counts = total * scale
    # Silicone creep: a slow first-order follower of the load (time constant ~0.8 s).
    a = np.exp(-1.0 / (0.8 * CYSKIN_FRAME_HZ))
    counts = counts + phys.creep * lfilter([1 - a], [1, -a], counts, axis=0)
    return counts, path


def simulate_cyskin(
    objects: Iterable[CySkinObject] = SCIMECA2020_OBJECTS,
    movements: Iterable[Movement] | None = None,
    morphologies: Iterable[FilterMorphology | str] = SCIMECA2020_MORPHOLOGIES,
    repeats: int = 10,
    seed: int | np.random.Generator = 0,
    *,
    session: str = "day1",
    rig: CySkinRig = CySkinRig(),
    start_ns: int = DEFAULT_START_NS,
    displacement: bool = False,
) -> Iterator[Trial]:
    """Touch every object under every (movement, morphology) pair ``repeats`` times.

    Yields trials in recording order: filters outermost (they are swapped by hand), then
    actions, repeats and objects. Each trial has a ``cyskin/0`` stream with ``taxels`` (100, 7)
    int32 raw capacitance (baseline included, 0..65535) and, if ``displacement``, a
    ``robot/displacement`` stream with the probe travel ``disp_mm`` (100, 3). The same seed
    gives the same touches whichever subset of objects and pairs is asked for, up to the
    session's slow baseline drift, which depends on when in the session a touch happens.
    """
    objs = list(objects)
    movs = list(sinusoid_grid() if movements is None else movements)
    morphs = [parse_morphology(m) if isinstance(m, str) else m for m in morphologies]
    base = seed_of(seed)
    if not isinstance(repeats, int | np.integer) or isinstance(repeats, bool) or repeats < 1:
        raise InputError(f"expected a positive number of repeats, got {repeats!r}", field="repeats")
    for what, items in (("objects", objs), ("movements", movs), ("morphologies", morphs)):
        if not items:
            raise InputError("expected at least one", field=what)
        ids = [x.name if what == "objects" else x.id for x in items]
        if len(set(ids)) != len(ids):
            raise InputError("the same one is given twice", field=what)
    for m in movs:
        if m.kind != "sinusoid":
            raise InputError(f"the CySkin rig runs sinusoid movements, got {m.kind!r}", field=m.id)

    rig_rng = keyed_rng(base, "rig")
    baseline = rig.baseline_counts + rig.baseline_sd * rig_rng.standard_normal(N_TAXELS)
    taxel_gain = np.clip(1.0 + rig.taxel_gain_sd * rig_rng.standard_normal(N_TAXELS), 0.5, 1.5)
    specimens = {o.name: Specimen.draw(keyed_rng(base, "specimen", o.name), rig) for o in objs}
    preload = {}
    for m in morphs:
        mean, sd = filter_physics(m).preload_counts
        preload[m.id] = mean + sd * keyed_rng(base, "preload", m.id).standard_normal(N_TAXELS)

    total = len(objs) * len(movs) * len(morphs) * repeats
    walk = keyed_rng(base, "session-drift", session).standard_normal((total, N_TAXELS))
    walk = np.cumsum(rig.session_drift_counts * walk, axis=0)
    # between touches: ascent, travel, 8 s for the filter to recover, descent (~10-12 s)
    clock = start_ns
    k = 0
    for morph in morphs:
        for mov in movs:
            for rep in range(repeats):
                for obj in objs:
                    rng = keyed_rng(base, "touch", session, obj.name, mov.id, morph.id, rep)
                    counts, path = simulate_touch(
                        obj,
                        mov,
                        morph,
                        rng,
                        rig=rig,
                        specimen=specimens[obj.name],
                        taxel_gain=taxel_gain,
                    )
                    n = counts.shape[0]
                    t_s = np.arange(n) / CYSKIN_FRAME_HZ
                    slope = rig.drift_counts_s * rng.standard_normal() + (
                        rig.taxel_drift_counts_s * rng.standard_normal(N_TAXELS)
                    )
                    raw = (
                        baseline
                        + preload[morph.id]
                        + walk[k]
                        + counts
                        + np.outer(t_s, slope)
                        + rig.noise_counts * rng.standard_normal(counts.shape)
                    )
                    if not np.isfinite(raw).all():  # never a wrapped integer in the file
                        raise InputError(
                            f"movement {mov.id}: the simulated signal is not finite",
                            field="movement",
                        )
                    taxels = np.clip(np.rint(raw), 0, ADC_MAX).astype(np.int32)
                    dev = clock + np.arange(n, dtype=np.int64) * FRAME_NS
                    clock = int(dev[-1]) + 10 * 10**9 + int(rng.integers(0, 2 * 10**9))
                    # host receive time: device time plus USB/CAN latency (1-3 ms)
                    t_ns = dev + rng.integers(1_000_000, 3_000_000, n)
                    t_ns = np.maximum.accumulate(t_ns)
                    streams = {
                        "cyskin/0": Stream(t_ns=t_ns, fields={"taxels": taxels}, device_t_ns=dev)
                    }
                    if displacement:
                        streams["robot/displacement"] = Stream(
                            t_ns=t_ns.copy(), fields={"disp_mm": path}, device_t_ns=dev.copy()
                        )
                    yield Trial(
                        trial_id=f"{obj.name}_{morph.id}_{mov.id}_{rep}",
                        sensor="cyskin",
                        object=obj.name,
                        movement=mov,
                        morphology=morph.record,
                        session=session,
                        labels=obj.labels,
                        start_ns=int(dev[0]),
                        streams=streams,
                        source="sim:cyskin",
                    )
                    k += 1


def count_cyskin(n_objects: int, n_movements: int, n_morphologies: int, repeats: int) -> int:
    return n_objects * n_movements * n_morphologies * repeats
