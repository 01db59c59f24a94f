"""Old home of the rigs, kept so ``tacticli.acquire`` imports keep working.

The serial side moved to ``tacticli.rig`` (``tsf``, ``serial``, ``emulate``) and the simulators to
``tacticli.sim`` (``objects``, ``seeding``, ``biotac``, ``cyskin``). ``tacticli.acquire.<old name>``
is the moved module itself (registered under the old name, not a copy). New code imports the new
paths; nothing in tacticli imports this package.
"""

from __future__ import annotations

import importlib
import sys

from tacticli.sim import *  # noqa: F403
from tacticli.sim import __all__  # noqa: F401

_MOVED = {
    "tsf": "tacticli.rig.tsf",
    "serial": "tacticli.rig.serial",
    "emulate": "tacticli.rig.emulate",
    "objects": "tacticli.sim.objects",
    "seeding": "tacticli.sim.seeding",
    "sim_biotac": "tacticli.sim.biotac",
    "sim_cyskin": "tacticli.sim.cyskin",
}

for _old, _new in _MOVED.items():
    globals()[_old] = sys.modules[f"{__name__}.{_old}"] = importlib.import_module(_new)
