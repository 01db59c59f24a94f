"""Object and morphology catalogues of the simulated rigs, and user-defined objects from YAML.

The physics modules (``sim_cyskin``, ``sim_biotac``) only see the frozen dataclasses defined here;
``yaml`` is imported inside :func:`load_objects_yaml` so that they stay free of it.

CySkin (Scimeca 2020): eight objects named like the published data, three letters for geometry
(``r`` round, ``s`` square = edged), texture (``r`` rough, ``s`` smooth) and stiffness (``h`` hard,
``s`` soft): ``rrh`` is round, rough and hard. Rough objects carry 3 mm protrusions at 2 mm pitch.

BioTac (Xu 2013): the ten objects in the order the paper numbers them. Their physical properties
(compliance, vibration roughness, thermal effusivity) are chosen so the simulated features order
the objects as the paper's Fig. 7 reports (see ``sim_biotac``).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path
from typing import Any

from tacticli.errors import FormatError, InputError
from tacticli.records import Morphology
from tacticli.yamlfile import load_yaml

GEOMETRIES = ("round", "edged")
TEXTURES = ("rough", "smooth")
STIFFNESSES = ("hard", "soft")


# ---------------------------------------------------------------------------------------------
# CySkin
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CySkinObject:
    """A probe target of the CySkin rig: a 20 x 20 mm top on a 30 mm tall body.

    ``geometry``: ``round`` (domed cylinder, 20 mm diameter) or ``edged`` (flat square top).
    ``texture``: ``rough`` tops carry ``protrusion_mm`` tall protrusions every ``pitch_mm``.
    ``stiffness``: ``hard`` (PLA) or ``soft`` (VeroBlack rubber, as soft as the filters).
    """

    name: str
    geometry: str
    texture: str
    stiffness: str
    protrusion_mm: float = 3.0
    pitch_mm: float = 2.0

    def __post_init__(self) -> None:
        for value, allowed, what in (
            (self.geometry, GEOMETRIES, "geometry"),
            (self.texture, TEXTURES, "texture"),
            (self.stiffness, STIFFNESSES, "stiffness"),
        ):
            if value not in allowed:
                raise InputError(f"expected one of {', '.join(allowed)}, got {value!r}", field=what)
        if self.pitch_mm <= 0 or self.protrusion_mm < 0:
            raise InputError("expected pitch_mm > 0 and protrusion_mm >= 0", field=self.name)

    @property
    def labels(self) -> dict[str, str]:
        return {"geometry": self.geometry, "texture": self.texture, "stiffness": self.stiffness}


def _scimeca_object(name: str) -> CySkinObject:
    g, t, s = name
    return CySkinObject(
        name=name,
        geometry="round" if g == "r" else "edged",
        texture="rough" if t == "r" else "smooth",
        stiffness="hard" if s == "h" else "soft",
    )


#: The eight objects of Scimeca 2020, in the order of the published data.
SCIMECA2020_OBJECTS: tuple[CySkinObject, ...] = tuple(
    _scimeca_object(n) for n in ("rrh", "rrs", "rsh", "rss", "srh", "srs", "ssh", "sss")
)


@dataclass(frozen=True)
class FilterMorphology:
    """A soft filter between object and taxels: a 2 mm base layer with conical protrusions.

    ``cone_mm`` = 0 is the flat layer. ``record`` is what trials carry; its id matches the
    published data's morphology names (``0mm``, ``3mm``, ``5mm``).
    """

    cone_mm: float
    pitch_mm: float = 2.0
    layer_mm: float = 2.0

    @property
    def id(self) -> str:
        return f"{self.cone_mm:g}mm"

    @property
    def record(self) -> Morphology:
        # Same wording as tacticli.importers.scimeca, so real and simulated sessions agree.
        if self.cone_mm == 0:
            text = f"{self.layer_mm:g} mm flat elastomer layer (0 mm protrusions)"
        else:
            text = (
                f"{self.layer_mm:g} mm elastomer layer with {self.cone_mm:g} mm conical "
                f"protrusions at {self.pitch_mm:g} mm pitch"
            )
        return Morphology(id=self.id, description=text)


SCIMECA2020_MORPHOLOGIES: tuple[FilterMorphology, ...] = (
    FilterMorphology(0.0),
    FilterMorphology(3.0),
    FilterMorphology(5.0),
)

_MORPHOLOGY_ALIASES = {
    "flat": 0.0,
    "flat2mm": 0.0,
    "cone3mm": 3.0,
    "cone5mm": 5.0,
}


def parse_morphology(name: str) -> FilterMorphology:
    """``0mm``/``flat2mm``/``flat``, ``3mm``/``cone3mm``, ``5mm``/``cone5mm``, or any ``<h>mm``."""
    key = name.strip().lower()
    if key in _MORPHOLOGY_ALIASES:
        return FilterMorphology(_MORPHOLOGY_ALIASES[key])
    digits = key.removeprefix("cone").removesuffix("mm")
    try:
        cone = float(digits)
    except ValueError:
        raise InputError(
            f"unknown morphology {name!r}; expected 0mm, 3mm, 5mm (or flat2mm, cone3mm, cone5mm)",
            field="morphology",
        ) from None
    if not 0 <= cone <= 10:
        raise InputError(f"cone height must be within 0..10 mm, got {cone:g}", field="morphology")
    return FilterMorphology(cone)


# ---------------------------------------------------------------------------------------------
# BioTac
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BioTacObject:
    """A target of the BioTac rig, described by the physics the three movements sense.

    - ``compliance_mm_n``: object compliance (mm of indentation per N); 0 for rigid bodies.
    - ``roughness``: RMS of the vibration (PAC counts) the texture excites when the fingertip
      slides at 20 mm/s under 1 N; smooth objects are well below the robot's motor noise (~25).
    - ``fineness_hz``: centre frequency of that vibration at 20 mm/s.
    - ``effusivity``: thermal effusivity sqrt(k rho c) in J m^-2 K^-1 s^-1/2; sets heat flow.
    - ``labels``: task -> class; ``object`` is always added.
    """

    name: str
    compliance_mm_n: float
    roughness: float
    fineness_hz: float
    effusivity: float
    labels: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for f in ("compliance_mm_n", "roughness", "fineness_hz", "effusivity"):
            v = getattr(self, f)
            if not v >= 0 or v != v or v == float("inf"):
                raise InputError(f"expected a finite number >= 0, got {v!r}", field=f)
        if self.fineness_hz <= 0 or self.effusivity <= 0:
            raise InputError("expected fineness_hz > 0 and effusivity > 0", field=self.name)

    def all_labels(self) -> dict[str, str]:
        return {"object": self.name, **dict(self.labels)}


def _xu(name: str, c: float, r: float, f: float, e: float) -> BioTacObject:
    return BioTacObject(
        name=name,
        compliance_mm_n=c,
        roughness=r,
        fineness_hz=f,
        effusivity=e,
        labels={
            "compliance": "rigid" if c < 0.1 else "compliant",
            "texture": "rough" if r >= 25 else "smooth",
            "thermal": "insulator" if e < 200 else "conductor",
        },
    )


#: The ten objects of Xu 2013 (Fig. 5), numbered 1..10 in this order.
#: Rigid: acrylic, brick, copper, wood. Rough: brick, damp sponge, foam, wood. Insulators:
#: feather, foam, plush toy, soft foam. Copper conducts best; damp sponge and feather share
#: a compliance (the paper's one misidentification).
XU2013_OBJECTS: tuple[BioTacObject, ...] = (
    _xu("acrylic", 0.0, 4.0, 90.0, 570.0),
    _xu("brick", 0.0, 150.0, 140.0, 1200.0),
    _xu("copper", 0.0, 5.0, 100.0, 37000.0),
    _xu("damp_sponge", 1.8, 48.0, 60.0, 650.0),
    _xu("feather", 2.0, 8.0, 50.0, 60.0),
    _xu("foam", 3.0, 85.0, 80.0, 45.0),
    _xu("plush_toy", 4.0, 9.0, 45.0, 70.0),
    _xu("silicone", 0.6, 10.0, 70.0, 800.0),
    _xu("soft_foam", 9.0, 7.0, 55.0, 35.0),
    _xu("wood", 0.02, 90.0, 110.0, 420.0),
)

BIOTAC_OBJECT_SETS: dict[str, tuple[BioTacObject, ...]] = {"xu2013": XU2013_OBJECTS}
CYSKIN_OBJECT_SETS: dict[str, tuple[CySkinObject, ...]] = {"scimeca2020": SCIMECA2020_OBJECTS}


# ---------------------------------------------------------------------------------------------
# YAML
# ---------------------------------------------------------------------------------------------
def load_objects_yaml(path: str | os.PathLike[str], sensor: str) -> tuple[Any, ...]:
    """Objects from a YAML file: a list of mappings (or ``{objects: [...]}``), one per object.

    BioTac keys: name, compliance_mm_n, roughness, fineness_hz, effusivity, labels (optional).
    CySkin keys: name, geometry, texture, stiffness, protrusion_mm, pitch_mm (last two optional).
    """
    p = Path(path)
    doc = load_yaml(p)
    if isinstance(doc, Mapping) and "objects" in doc:
        doc = doc["objects"]
    if not isinstance(doc, Sequence) or isinstance(doc, str) or not doc:
        raise FormatError("expected a non-empty list of objects", path=p, field="objects")
    cls = BioTacObject if sensor == "biotac" else CySkinObject
    known = {f.name for f in fields(cls)}
    out = []
    for i, item in enumerate(doc):
        where = f"objects[{i}]"
        if not isinstance(item, Mapping):
            raise FormatError("expected a mapping of object properties", path=p, field=where)
        extra = sorted(set(item) - known)
        if extra:
            raise FormatError(
                f"unknown key {extra[0]!r}; expected {', '.join(sorted(known))}",
                path=p,
                field=where,
            )
        missing = sorted(
            f.name
            for f in fields(cls)
            if f.name not in item and f.default is MISSING and f.default_factory is MISSING
        )
        if missing:
            raise FormatError(f"missing key {missing[0]!r}", path=p, field=where)
        kwargs = dict(item)
        kwargs["name"] = str(kwargs["name"])
        try:
            if cls is BioTacObject:
                for k in ("compliance_mm_n", "roughness", "fineness_hz", "effusivity"):
                    kwargs[k] = float(kwargs[k])
                kwargs["labels"] = {
                    str(k): str(v) for k, v in dict(kwargs.get("labels", {})).items()
                }
            else:
                for k in ("protrusion_mm", "pitch_mm"):
                    if k in kwargs:
                        kwargs[k] = float(kwargs[k])
            out.append(cls(**kwargs))
        except (TypeError, ValueError) as exc:
            raise FormatError(f"bad value: {exc}", path=p, field=where) from exc
        except InputError as exc:
            raise FormatError(str(exc), path=p, field=where) from exc
    names = [o.name for o in out]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise FormatError(f"object {dup!r} is defined twice", path=p, field="name")
    return tuple(out)


def resolve_objects(spec: str, sensor: str) -> tuple[Any, ...]:
    """A named object set (``xu2013``, ``scimeca2020``) or a YAML file path."""
    sets: Mapping[str, tuple[Any, ...]] = (
        BIOTAC_OBJECT_SETS if sensor == "biotac" else CYSKIN_OBJECT_SETS
    )
    if spec in sets:
        return sets[spec]
    if spec.endswith((".yaml", ".yml")) or os.path.sep in spec or Path(spec).is_file():
        if not Path(spec).is_file():
            raise InputError("no such object file", path=spec, field="--objects")
        return load_objects_yaml(spec, sensor)
    raise InputError(
        f"unknown object set {spec!r}; expected {', '.join(sets)} or a YAML file",
        field="--objects",
    )
