"""A simulated BioTac rig after Xu, Loeb & Fishel 2013: one fingertip, three exploratory movements.

A Shadow hand's index finger, with a BioTac, approaches an object for 0.5 s, touches it and runs
one movement. The sensor reports at 100 Hz: 19 electrode impedances, fluid pressure PDC, heat
flow TAC, temperature TDC (12-bit values) and 22 samples of vibration PAC per frame (2.2 kHz).
The robot reports fingertip travel in ``robot/displacement`` (``disp_mm``: normal travel for
press and static contact, distance slid for the slide).

- ``press`` (~1.47 N held 4 s): the skin bulges laterally, raising electrode E18 (index 17);
  a compliant object cups the fingertip, so travel grows and bulging shrinks with compliance.
  ``log(dE18 / d disp)`` is nearly independent of the applied force, as the paper found.
- ``slide`` (1 N, 2 cm at 20 mm/s, the middle 1.4 cm analysed): texture vibration whose power
  grows with roughness rides on the finger motors' hum; smooth objects drown in motor noise.
- ``static`` (~2.59 N held 15 s): the cooler skin meets the thermistor (the same early TAC peak
  for every object), then heat flows into the object at a rate set by its effusivity relative to
  the fingertip's; TAC follows the rate of cooling, TDC the temperature itself.

Sessions are days: room temperature (so TDC), electrode and pressure baselines, tendon
calibration (displacement gain), motor noise and the finger-object temperature gradient
wander from day to day as random walks, as the paper saw.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.signal import butter, lfilter, sosfilt

from tacticli.errors import InputError
from tacticli.records import (
    BIOTAC_FRAME_HZ,
    BIOTAC_N_ELECTRODES,
    BIOTAC_N_PAC,
    Movement,
    Stream,
    Trial,
)
from tacticli.sim.objects import XU2013_OBJECTS, BioTacObject
from tacticli.sim.seeding import keyed_rng, seed_of

PAC_HZ = BIOTAC_FRAME_HZ * BIOTAC_N_PAC  # 2200 Hz
FRAME_NS = round(1e9 / BIOTAC_FRAME_HZ)
ADC_MAX = 4095
PRE_CONTACT_S = 0.5
E18 = 17
#: 2020-01-01T09:00:00Z; day k starts k days later.
DEFAULT_START_NS = (1_577_836_800 + 9 * 3600) * 10**9
DAY_NS = 86_400 * 10**9

#: Electrode values of a BioTac at rest, like the PHAC-2 recordings (ADC counts).
REST_ELECTRODES = np.array(
    [3320, 3684, 3683, 3604, 3679, 3520, 3293, 3417, 3390, 3490,
     3158, 3646, 3676, 3559, 3662, 3579, 3614, 3675, 3625],
    dtype=float,
)  # fmt: skip
#: How strongly each electrode's impedance falls under a tip contact (E7-E10, E17 most).
CONTACT_PATTERN = np.array(
    [0.1, 0.05, 0.02, 0.1, 0.05, 0.15, 1.0, 0.9, 1.0, 0.8,
     0.3, 0.1, 0.05, 0.15, 0.05, 0.1, 0.7, 0.0, 0.05],
    dtype=float,
)  # fmt: skip

PRESS = Movement(id="press", kind="press", params={"force_n": 1.47, "hold_s": 4.0}, duration_s=4.6)
SLIDE = Movement(
    id="slide",
    kind="slide",
    params={"force_n": 1.0, "speed_mm_s": 20.0, "distance_mm": 20.0, "window_mm": 14.0},
    duration_s=2.45,
)
STATIC = Movement(
    id="static", kind="static", params={"force_n": 2.59, "hold_s": 15.0}, duration_s=15.8
)
#: The three movements of Xu 2013, in the paper's order (compliance, texture, thermal).
XU2013_MOVEMENTS: tuple[Movement, ...] = (PRESS, SLIDE, STATIC)


@dataclass(frozen=True)
class BioTacRig:
    """Fingertip physics, sensor noise, and how much each quantity wanders per trial and day."""

    finger_compliance_mm_n: float = 1.0  # skin + fluid
    bulge_counts_mm: float = 70.0  # E18 rise per mm of lateral bulge
    cupping: float = 0.5  # how fast a compliant object suppresses bulging
    pdc_counts_n: float = 80.0
    contact_counts_n: float = 30.0  # electrode fall per N under the contact centre
    pac_counts_n: float = 60.0  # PAC swing per N of pressure change (AC coupled)
    finger_effusivity: float = 3000.0
    skin_step_c: float = 0.08  # cooler skin meeting the thermistor (the early TAC peak)
    heat_coeff: float = 0.042  # thermistor cooling per sqrt(s) per K of gradient at ε = 1
    gradient_c: float = 10.0  # heated finger above the room
    tac_counts_c_s: float = 1500.0
    tdc_counts_c: float = 65.0
    motor_counts: float = 25.0  # RMS of the finger motors' hum in PAC while moving
    electrode_noise: float = 1.2
    pdc_noise: float = 1.5
    tac_noise: float = 1.0
    tac_wander: float = 1.5  # slow TAC baseline wander (air currents), RMS counts
    pac_noise: float = 3.0
    # scatter per trial
    force_sd: float = 0.10  # relative: joint and tendon friction
    location_sd: float = 0.04  # log: where on the object and fingertip the contact lands
    speed_sd: float = 0.06
    motor_sd: float = 0.12
    contact_resistance: float = 0.3  # thermal, relative; log-sd below
    contact_resistance_sd: float = 0.6
    # drift per day (random-walk step)
    ambient_c: float = 1.0
    disp_gain_sd: float = 0.06
    bulge_gain_sd: float = 0.05
    force_offset_n: float = 0.04
    motor_day_sd: float = 0.12
    gradient_day_sd: float = 0.07
    electrode_day: float = 8.0
    pdc_day: float = 20.0
    object_day_sd: float = 0.08  # per object and day (log): placement, moisture, shims, dust


@dataclass(frozen=True)
class Day:
    """The state of rig and room on one session day."""

    ambient_c: float
    disp_gain: float
    bulge_gain: float
    force_offset_n: float
    motor: float
    gradient: float
    electrodes: np.ndarray  # (19,) baseline shift
    pdc: float
    objects: dict[str, np.ndarray]  # name -> (4,) log factors: compliance, texture, thermal, seat


def _days(base: int, n: int, objects: Sequence[BioTacObject], rig: BioTacRig) -> list[Day]:
    rng = keyed_rng(base, "days")

    def drift(width: int) -> np.ndarray:
        # Steady drift in a direction of its own per quantity, plus day-to-day noise: day 3
        # is reliably further from day 1 than day 2 is.
        direction = rng.choice([-1.0, 1.0], width)
        steps = direction * (1 + 0.3 * rng.standard_normal((n, width)))
        steps += 0.5 * rng.standard_normal((n, width))
        steps[0] = 0.0
        return np.cumsum(steps, axis=0)

    walk = drift(8)
    e_walk = drift(BIOTAC_N_ELECTRODES)
    out = []
    for k in range(n):
        w = walk[k]
        per_obj = {
            o.name: rig.object_day_sd * keyed_rng(base, "object-day", o.name, k).standard_normal(4)
            for o in objects
        }
        out.append(
            Day(
                ambient_c=22.0 + rig.ambient_c * w[0],
                disp_gain=float(np.exp(rig.disp_gain_sd * w[1])),
                bulge_gain=float(np.exp(rig.bulge_gain_sd * w[2])),
                force_offset_n=rig.force_offset_n * w[3],
                motor=float(np.exp(rig.motor_day_sd * w[4])),
                gradient=float(np.exp(rig.gradient_day_sd * w[5])),
                electrodes=rig.electrode_day * e_walk[k],
                pdc=rig.pdc_day * w[6],
                objects=per_obj,
            )
        )
    return out


@dataclass(frozen=True)
class _Sensor:
    electrodes: np.ndarray
    pdc: float
    tac: float
    tdc: float
    pac: float


def _sensor(base: int) -> _Sensor:
    rng = keyed_rng(base, "sensor")
    return _Sensor(
        electrodes=REST_ELECTRODES + 20.0 * rng.standard_normal(BIOTAC_N_ELECTRODES),
        pdc=980.0 + 40.0 * rng.standard_normal(),
        tac=2060.0 + 15.0 * rng.standard_normal(),
        tdc=1960.0 + 30.0 * rng.standard_normal(),
        pac=2048.0 + 8.0 * rng.standard_normal(),
    )


def _ar1(rng: np.random.Generator, n: int, rms: float, tau_samples: float) -> np.ndarray:
    """Slow wander: first-order autoregressive noise with the given RMS and correlation time."""
    a = np.exp(-1.0 / tau_samples)
    x = lfilter([np.sqrt(1 - a * a)], [1, -a], rng.standard_normal(n))
    return rms * x


@functools.lru_cache(maxsize=256)
def _bandpass(lo: float, hi: float) -> np.ndarray:
    return butter(2, [lo, min(hi, 0.45 * PAC_HZ)], btype="bandpass", fs=PAC_HZ, output="sos")


def _band(rng: np.random.Generator, n: int, lo: float, hi: float, rms: float) -> np.ndarray:
    """Band-limited noise at PAC rate, scaled to ``rms`` (band edges rounded to 0.5 Hz)."""
    sos = _bandpass(round(lo * 2) / 2, round(hi * 2) / 2)
    x = sosfilt(sos, rng.standard_normal(n + 400))[400:]
    return x * (rms / max(float(np.std(x)), 1e-12))


_HP_PAC = butter(1, 10.0, btype="highpass", fs=PAC_HZ, output="sos")


def simulate_movement(
    obj: BioTacObject,
    movement: Movement,
    rng: np.random.Generator,
    *,
    day: Day | None = None,
    sensor: _Sensor | None = None,
    rig: BioTacRig = BioTacRig(),
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """One movement on one object: BioTac fields (uint16) and (T, 1) displacement in mm."""
    if movement.kind not in ("press", "slide", "static"):
        raise InputError(
            f"the BioTac rig runs press, slide or static movements, got {movement.kind!r}",
            field=movement.id,
        )
    day = day or _days(0, 1, [obj], rig)[0]
    sensor = sensor or _sensor(0)
    p = movement.params
    n = round(movement.duration_s * BIOTAC_FRAME_HZ)
    t = np.arange(n) / BIOTAC_FRAME_HZ
    t_c = PRE_CONTACT_S + 0.05 * rng.random()
    tau = np.clip(t - t_c, 0.0, None)
    touching = t >= t_c
    obj_day = day.objects.get(obj.name, np.zeros(4))

    # -- force and mechanics ----------------------------------------------------------------
    f_nom = float(p.get("force_n", 1.0))
    force = max(0.05, (f_nom + day.force_offset_n) * (1 + rig.force_sd * rng.standard_normal()))
    wobble = 1 + 0.015 * np.sin(2 * np.pi * 0.4 * t + 2 * np.pi * rng.random())
    f = np.where(touching, force * (1 - np.exp(-tau / 0.12)) * wobble, 0.0)
    c_f = rig.finger_compliance_mm_n
    c_o = obj.compliance_mm_n * np.exp(0.05 * rng.standard_normal() + obj_day[0])
    c_o_t = c_o * (1 + 0.12 * (1 - np.exp(-tau / 1.0)))  # viscoelastic creep
    location = np.exp(rig.location_sd * rng.standard_normal() + 0.5 * obj_day[3])
    bulge = f * c_f / (1 + rig.cupping * c_o_t)  # mm of lateral bulge at E18

    approach = 4.0 * np.minimum(t, t_c)  # mm travelled before contact
    normal = approach + day.disp_gain * f * (c_f + c_o_t) + 0.01 * rng.standard_normal(n)

    e = sensor.electrodes + day.electrodes
    electrodes = np.tile(e, (n, 1))
    spread = 1 + 0.3 * c_o_t
    electrodes -= (rig.contact_counts_n * f / spread)[:, None] * CONTACT_PATTERN * location
    electrodes[:, E18] += rig.bulge_counts_mm * day.bulge_gain * location * bulge
    electrodes += rig.electrode_noise * rng.standard_normal((n, BIOTAC_N_ELECTRODES))
    electrodes += _ar1(rng, n, 1.0, 200.0)[:, None]

    pressure = rig.pdc_counts_n * f / (1 + 0.05 * c_o_t)
    pdc = sensor.pdc + day.pdc + pressure + rig.pdc_noise * rng.standard_normal(n)

    # -- thermal ----------------------------------------------------------------------------
    contact_r = rig.contact_resistance * np.exp(rig.contact_resistance_sd * rng.standard_normal())
    eps = 1.0 / (1.0 + rig.finger_effusivity / obj.effusivity + contact_r)
    gradient = rig.gradient_c * day.gradient * np.exp(obj_day[2]) + 0.2 * rng.standard_normal()
    chi = np.clip(f / 2.59, 0.0, 1.0)  # how much skin reaches the thermistor
    tau0 = 3.0
    dTdt = -chi * (
        rig.skin_step_c / 1.5 * np.exp(-tau / 1.5)
        + rig.heat_coeff * eps * gradient / (2 * np.sqrt(tau + tau0))
    )
    dTdt = np.where(touching, dTdt, 0.0)
    temp = day.ambient_c + rig.gradient_c + np.cumsum(dTdt) / BIOTAC_FRAME_HZ
    tac = (
        sensor.tac
        - rig.tac_counts_c_s * dTdt
        + _ar1(rng, n, rig.tac_wander, 200.0)
        + rig.tac_noise * rng.standard_normal(n)
    )
    tdc = sensor.tdc + rig.tdc_counts_c * (temp - 32.0) + 0.8 * rng.standard_normal(n)

    # -- vibration (PAC at 2.2 kHz) ----------------------------------------------------------
    m = n * BIOTAC_N_PAC
    ts = np.arange(m) / PAC_HZ
    f_hi = np.interp(ts, t, f)
    pac = sosfilt(_HP_PAC, rig.pac_counts_n * f_hi) + rig.pac_noise * rng.standard_normal(m)
    motor_rms = rig.motor_counts * day.motor * np.exp(rig.motor_sd * rng.standard_normal())
    moving = np.where(ts < t_c + 0.3, 1.0, 0.12)  # approach and force ramp, then holding torque
    disp = normal
    if movement.kind == "slide":
        speed = float(p.get("speed_mm_s", 20.0)) * np.exp(rig.speed_sd * rng.standard_normal())
        dist = float(p.get("distance_mm", 20.0))
        t_s = t_c + 0.5  # force is set first, then the slide starts
        ramp = 0.15
        cruise = max(dist / speed - ramp, 0.0)
        # trapezoidal velocity: accelerate over `ramp`, cruise, decelerate over `ramp`
        knots_t = t_s + np.array([0.0, ramp, ramp + cruise, 2 * ramp + cruise])
        knots_v = np.array([0.0, speed, speed, 0.0])
        vel = np.interp(ts, knots_t, knots_v, left=0.0, right=0.0)
        x = np.cumsum(vel) / PAC_HZ
        disp = np.interp(t, ts, x)
        sliding = vel / speed
        moving = np.maximum(moving, 0.5 * (ts < t_s)) + sliding
        v_rel = speed / 20.0
        tex_rms = (
            obj.roughness
            * v_rel**0.7
            * np.sqrt(force)
            * np.exp(obj_day[1] + 0.08 * rng.standard_normal())
        )
        fc = obj.fineness_hz * v_rel
        pac += sliding * _band(rng, m, fc / 1.6, fc * 1.6, tex_rms)
    hum_f = 120.0 * (1 + 0.02 * rng.standard_normal())
    phases = 2 * np.pi * rng.random(3)
    tones = sum(
        a * np.sin(2 * np.pi * k * hum_f * ts + ph)
        for k, a, ph in zip((1, 2, 3), (1.0, 0.5, 0.3), phases, strict=True)
    )
    hum = 0.6 * tones / np.sqrt(0.5 * (1 + 0.25 + 0.09)) + 0.8 * _band(rng, m, 40.0, 800.0, 1.0)
    pac += sensor.pac + moving * motor_rms * hum

    def adc(x: np.ndarray) -> np.ndarray:
        return np.clip(np.rint(x), 0, ADC_MAX).astype(np.uint16)

    fields = {
        "electrodes": adc(electrodes),
        "pdc": adc(pdc),
        "tac": adc(tac),
        "tdc": adc(tdc),
        "pac": adc(pac).reshape(n, BIOTAC_N_PAC),
    }
    return fields, np.asarray(disp, float).reshape(n, 1)


def session_names(n: int) -> list[str]:
    return [f"day{k + 1}" for k in range(n)]


def xu_movements(names: Iterable[str], field: str = "movements") -> list[Movement]:
    """The named movements of :data:`XU2013_MOVEMENTS` (press, slide, static), in the order
    named; unknown, missing or repeated names are an :class:`InputError` about ``field``."""
    known = {m.id: m for m in XU2013_MOVEMENTS}
    names = [str(n).strip() for n in names if str(n).strip()]
    unknown = [n for n in names if n not in known]
    if unknown or not names:
        raise InputError(
            f"unknown movement {unknown[0]!r}; expected press, slide or static"
            if unknown
            else "expected at least one movement",
            field=field,
        )
    if len(set(names)) != len(names):
        raise InputError("a movement is given twice", field=field)
    return [known[n] for n in names]


MODELS = ("biotac", "sp")
#: Rest values of the BioTac SP's five extra electrodes (ADC counts) and the tip electrodes
#: whose contact response they follow.
SP_EXTRA_REST = np.array([3400.0, 3450.0, 3380.0, 3500.0, 3420.0])
SP_EXTRA_FOLLOW = np.array([6, 7, 8, 9, 16])


def _sp_fields(fields: dict[str, np.ndarray], rng: np.random.Generator) -> dict[str, np.ndarray]:
    """A BioTac's fields as a BioTac SP's: five more electrodes (E20-E24)."""
    e = fields["electrodes"].astype(float)
    follow = e[:, SP_EXTRA_FOLLOW] - e[:1, SP_EXTRA_FOLLOW]
    extra = SP_EXTRA_REST + 0.6 * follow + 3.0 * rng.standard_normal(follow.shape)
    extra = np.clip(np.round(extra), 0, 4095).astype(np.uint16)
    return {**fields, "electrodes": np.concatenate([fields["electrodes"], extra], axis=1)}


def simulate_biotac(
    objects: Iterable[BioTacObject] = XU2013_OBJECTS,
    movements: Iterable[Movement] = XU2013_MOVEMENTS,
    trials: int = 5,
    sessions: int = 3,
    seed: int | np.random.Generator = 0,
    *,
    rig: BioTacRig = BioTacRig(),
    start_ns: int = DEFAULT_START_NS,
    only_sessions: Iterable[str] | None = None,
    model: str = "biotac",
) -> Iterator[Trial]:
    """``trials`` of every movement on every object, on each of ``sessions`` days.

    ``model="sp"`` simulates a BioTac SP: 24 electrodes (the five extra ones, on the sides of
    the SP's core, follow the contact of the tip electrodes E7-E10 and E17 at 60 % with noise
    of their own), sensor ``biotac-sp``; every other channel as the BioTac's.

    Yields in recording order: day, object, repetition, movement. Each trial has a
    ``biotac/F0`` stream (``electrodes`` (T, 19), ``pdc``, ``tac``, ``tdc`` (T,), ``pac``
    (T, 22), all uint16) and ``robot/displacement`` (``disp_mm`` (T, 1)); sessions are named
    ``day1``, ``day2``, ... The same seed gives the same trials for any subset asked for,
    so ``only_sessions`` (day names) yields exactly those days' trials of the full study.
    """
    objs = list(objects)
    movs = list(movements)
    base = seed_of(seed)
    for name, v in (("trials", trials), ("sessions", sessions)):
        if not isinstance(v, int | np.integer) or isinstance(v, bool) or v < 1:
            raise InputError(f"expected a positive integer, got {v!r}", field=name)
    for what, ids in (("objects", [o.name for o in objs]), ("movements", [m.id for m in movs])):
        if not ids:
            raise InputError("expected at least one", field=what)
        if len(set(ids)) != len(ids):
            raise InputError("the same one is given twice", field=what)
    for mv in movs:
        if mv.kind not in ("press", "slide", "static"):
            raise InputError(
                f"the BioTac rig runs press, slide or static movements, got {mv.kind!r}",
                field=mv.id,
            )
    if model not in MODELS:
        raise InputError(f"expected one of {', '.join(MODELS)}, got {model!r}", field="model")
    sensor = _sensor(base)
    days = _days(base, sessions, objs, rig)
    names = session_names(sessions)
    keep = set(names if only_sessions is None else only_sessions)
    if keep - set(names):
        raise InputError(f"no such session {sorted(keep - set(names))[0]!r}", field="sessions")
    for k, (name, day) in enumerate(zip(names, days, strict=True)):
        if name not in keep:
            continue
        clock = start_ns + k * DAY_NS
        for obj in objs:
            for rep in range(trials):
                for mv in movs:
                    rng = keyed_rng(base, "trial", k, obj.name, mv.id, rep)
                    fields, disp = simulate_movement(obj, mv, rng, day=day, sensor=sensor, rig=rig)
                    if model == "sp":
                        fields = _sp_fields(fields, keyed_rng(base, "sp", k, obj.name, mv.id, rep))
                    n = disp.shape[0]
                    dev = clock + np.arange(n, dtype=np.int64) * FRAME_NS
                    t_ns = np.maximum.accumulate(dev + rng.integers(1_000_000, 3_000_000, n))
                    yield Trial(
                        trial_id=f"{name}_{obj.name}_{mv.id}_{rep}",
                        sensor="biotac-sp" if model == "sp" else "biotac",
                        object=obj.name,
                        movement=mv,
                        session=name,
                        labels=obj.all_labels(),
                        start_ns=int(dev[0]),
                        streams={
                            "biotac/F0": Stream(t_ns=t_ns, fields=fields, device_t_ns=dev),
                            "robot/displacement": Stream(
                                t_ns=t_ns.copy(), fields={"disp_mm": disp}, device_t_ns=dev.copy()
                            ),
                        },
                        source="sim:biotac",
                    )
                    # the next movement starts after a pause; objects are reseated between reps
                    clock = int(dev[-1]) + (5 + int(rng.integers(0, 3))) * 10**9
