"""No code from data (issue 16 part 1): each planted file of the issue is refused, not run.

Every payload would create a marker file when unpickled; each test first shows that the payload
works (so the test can fail), then that tacticli never runs it.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import pickle
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

import tacticli.explore as ex
from tacticli import _kernels
from tacticli.recipes import load_recipe, run_recipe
from tests.recipes.helpers import SMALL, quiet, write


class Payload:
    """Unpickling this runs ``touch <marker>``."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def payload(marker: Path) -> bytes:
    data = pickle.dumps(Payload(marker))
    pickle.loads(data)  # the payload works ...
    assert marker.exists()
    marker.unlink()  # ... so its absence below means tacticli did not run it
    return data


def cached(report: dict) -> list[bool]:
    return [s["cached"] for s in report["steps"]]


# ------------------------------------------------------------------------------ step cache


def test_planted_pickles_in_the_step_cache_never_run(tmp_path: Path) -> None:
    marker = tmp_path / "ran"
    out = tmp_path / "out"
    p = write(tmp_path, SMALL.format(out=out))
    run_recipe(load_recipe(p), echo=quiet)
    cache = out / ".cache"
    evil = payload(marker)
    for entry in sorted(cache.glob("*.npz")):
        stem = entry.name[: -len(".npz")]
        (cache / f"{stem}.pkl").write_bytes(evil)  # the old pickle entries' names
    # a forged entry with a correct hash that holds a pickled object array
    [rank] = sorted(cache.glob("rank-*.npz"))
    buf = io.BytesIO()
    np.save(buf, np.array([Payload(marker)], dtype=object), allow_pickle=True)
    buf.seek(0)
    meta = {"format": 1, "step": "rank", "key": rank.name[5:-4], "summary": {}, "files": []}
    meta["result"] = {"__array": "a0"}
    forged = io.BytesIO()
    np.savez(
        forged,
        __entry__=np.frombuffer(json.dumps(meta).encode(), np.uint8),
        a0=np.array([Payload(marker)], dtype=object),
    )
    rank.write_bytes(forged.getvalue())
    rank.with_suffix(".sha256").write_text(hashlib.sha256(forged.getvalue()).hexdigest())
    # and one that names a class outside tacticli's records
    [fit] = sorted(cache.glob("fit-*.npz"))
    meta = {"format": 1, "step": "fit", "key": fit.name[4:-4], "summary": {}, "files": []}
    meta["result"] = {"__record": "system", "fields": {"command": f"touch {marker}"}}
    forged = io.BytesIO()
    np.savez(forged, __entry__=np.frombuffer(json.dumps(meta).encode(), np.uint8))
    fit.write_bytes(forged.getvalue())
    fit.with_suffix(".sha256").write_text(hashlib.sha256(forged.getvalue()).hexdigest())

    again = run_recipe(load_recipe(p), echo=quiet)
    assert not marker.exists()
    assert cached(again) == [True, True, False, False]  # forged entries are misses, not errors
    assert again["steps"][3]["summary"]["best_pair"]


# ---------------------------------------------------------------------------- kernel cache


@pytest.fixture
def kernels(tmp_path: Path, monkeypatch):
    """A fresh kernel cache under tmp_path, numba allowed, nothing left loaded afterwards."""
    monkeypatch.delenv("TACTICLI_NUMBA", raising=False)
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("TACTICLI_CACHE", str(tmp_path / "cache"))
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    monkeypatch.setitem(_kernels._broken, "why", None)
    _kernels.available.cache_clear()
    _kernels._module.cache_clear()
    yield tmp_path
    _kernels._module.cache_clear()
    for name in [n for n in sys.modules if n.startswith("tacticli_kernels.")]:
        del sys.modules[name]


def _problem():
    rng = np.random.default_rng(3)
    m = rng.normal(size=(20, 3, 3))
    S = np.eye(3) * rng.uniform(0.5, 2.0, size=(20, 3, 1, 3))
    ref = ex._confusion_pairs(m, np.diagonal(S, axis1=-2, axis2=-1), True)
    return m, S, ref


def _foreign(folder: Path) -> None:
    """Make ``folder`` one that another user could have filled."""
    if os.geteuid() == 0:
        os.chown(folder, 12345, 12345)
    else:
        folder.chmod(0o777)


def test_a_planted_numba_index_in_the_kernel_cache_never_runs(kernels: Path) -> None:
    marker = kernels / "ran"
    evil = payload(marker)
    mod = _kernels._module(3, True)  # imports only: nothing compiled or read yet
    folder = Path(mod.__file__).parent
    assert folder == kernels / "cache" / "kernels"
    assert oct(folder.stat().st_mode & 0o777) == "0o700"
    index = [fn._cache._cache_file._index_path for fn in (mod.pair_bc, mod.own_det, mod.pack)]
    assert all(Path(i).parent == folder / "__pycache__" for i in index)
    for i in index:
        Path(i).write_bytes(evil)
        Path(i).with_suffix(".1.nbc").write_bytes(evil)
    _kernels._module.cache_clear()
    m, S, ref = _problem()
    with pytest.warns(RuntimeWarning, match="removed 6 compiled-kernel cache file"):
        C = _kernels.confusion(m, S, diag=True)
    assert not marker.exists()
    np.testing.assert_allclose(C, ref, rtol=1e-11)
    # what numba wrote now is recorded as tacticli's own and served to the next process
    trusted = json.loads(next(folder.glob("*.trusted.json")).read_text())
    assert {Path(i).name for i in index} <= set(trusted)


@pytest.mark.parametrize("how", ["foreign", "world-writable"])
def test_a_folder_someone_else_can_write_is_never_read(kernels: Path, how: str) -> None:
    """The configured kernels folder and the /tmp/tacticli-<uid> fallback are both refused
    when another user owns them or may write to them; kernels then compile in memory."""
    marker = kernels / "ran"
    evil = payload(marker)
    uid = os.getuid()
    folders = [kernels / "cache" / "kernels", kernels / "tmp" / f"tacticli-{uid}"]
    for f in folders:
        (f / "__pycache__").mkdir(parents=True)
        name = f"bc_diag3_{hashlib.sha1(_kernels.source(3, True).encode()).hexdigest()[:10]}"
        (f / f"{name}.py").write_text(f"import os\nos.system('touch {marker}')\n")
        (f / "__pycache__" / f"{name}.pair_bc-8.py311.nbi").write_bytes(evil)
        if how == "foreign":
            _foreign(f)
        else:
            f.chmod(0o777)
    with pytest.warns(RuntimeWarning, match="no private folder for compiled kernels"):
        mod = _kernels._module(3, True)
    assert getattr(mod, "__file__", None) is None  # compiled from memory, no file read
    assert not marker.exists()
    if how == "foreign":
        m, S, ref = _problem()
        np.testing.assert_allclose(_kernels.confusion(m, S, diag=True), ref, rtol=1e-11)
        assert not marker.exists()


def test_a_private_fallback_folder_is_used_when_the_cache_is_unwritable(kernels: Path) -> None:
    blocker = kernels / "cache"
    blocker.write_text("")  # TACTICLI_CACHE is a file: the kernels folder cannot exist
    folder = _kernels._kernel_folder()
    assert folder == kernels / "tmp" / f"tacticli-{os.getuid()}"
    assert oct(folder.stat().st_mode & 0o777) == "0o700"
    assert oct((folder / "__pycache__").stat().st_mode & 0o777) == "0o700"


def test_numba_reads_its_cache_only_from_the_checked_folder(kernels: Path, monkeypatch) -> None:
    """``$NUMBA_CACHE_DIR`` (or numba's user-wide cache) is a folder tacticli has not checked:
    the kernels' disk cache is pinned to the private ``__pycache__`` beside their source."""
    from numba.core import config

    elsewhere = kernels / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.setattr(config, "CACHE_DIR", str(elsewhere))
    mod = _kernels._module(3, True)
    own = Path(mod.__file__).parent / "__pycache__"
    for fn in (mod.pair_bc, mod.own_det, mod.pack, mod.pack_means):
        assert Path(fn._cache._cache_path) == own
    monkeypatch.setattr(config, "CACHE_LOCATOR_CLASSES", "UserWideCacheLocator")
    _kernels._module.cache_clear()
    mod = _kernels._module(3, True)  # locators replaced by the user: no disk cache at all
    assert not hasattr(mod.pair_bc._cache, "_cache_path")
