"""``tacticli.acquire`` (the rigs' old home) still imports, as aliases of the moved modules."""

from __future__ import annotations

import importlib

import pytest


@pytest.mark.parametrize(
    ("old", "new"),
    [
        ("tacticli.acquire.tsf", "tacticli.rig.tsf"),
        ("tacticli.acquire.serial", "tacticli.rig.serial"),
        ("tacticli.acquire.emulate", "tacticli.rig.emulate"),
        ("tacticli.acquire.objects", "tacticli.sim.objects"),
        ("tacticli.acquire.seeding", "tacticli.sim.seeding"),
        ("tacticli.acquire.sim_biotac", "tacticli.sim.biotac"),
        ("tacticli.acquire.sim_cyskin", "tacticli.sim.cyskin"),
    ],
)
def test_old_module_paths_are_the_new_modules(old, new):
    assert importlib.import_module(old) is importlib.import_module(new)


def test_old_package_reexports_the_simulators():
    import tacticli.acquire as old
    import tacticli.sim as new

    assert old.record_simulation is new.record_simulation
    assert old.simulate_cyskin is new.simulate_cyskin
