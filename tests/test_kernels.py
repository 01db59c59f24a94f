"""The compiled Bhattacharyya kernel (tacticli._kernels) against numpy's path and a plain loop."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import tacticli.explore as ex
from tacticli import _kernels
from tacticli.errors import InputError
from tacticli.explore import confusion_matrix
from tests.gaussians import bc_loop, random_spd


def _problem(seed: int, P: int, K: int, d: int, diag: bool = False):
    rng = np.random.default_rng(seed)
    m = rng.normal(size=(P, K, d)) * rng.uniform(0.2, 3.0, size=(P, 1, 1))
    sd = rng.uniform(0.5, 2.0, size=d)  # unequal units per dimension
    S = random_spd(rng, d, (P, K)) * np.outer(sd, sd)
    return m, (S * np.eye(d) if diag else S)


def _numpy_path(m: np.ndarray, S: np.ndarray) -> np.ndarray:
    """numpy's elimination on the same problem, rescaled as confusion_matrix does."""
    scale = np.sqrt(np.diagonal(S, axis1=-2, axis2=-1).mean(axis=1))
    return ex._confusion_pairs(
        m / scale[:, None, :], S / (scale[:, None, :, None] * scale[:, None, None, :]), False
    )


@pytest.fixture(autouse=True)
def numba_on(monkeypatch):
    """numba allowed whatever the caller's TACTICLI_NUMBA, and no state left behind."""
    monkeypatch.delenv("TACTICLI_NUMBA", raising=False)
    monkeypatch.setitem(_kernels._broken, "why", None)
    _kernels.available.cache_clear()
    yield
    _kernels.available.cache_clear()


@pytest.fixture
def always_compiled(monkeypatch):
    """Route every confusion through the kernel, however small."""
    monkeypatch.setattr(_kernels, "MIN_MATRICES", 0)
    monkeypatch.setattr(_kernels, "COLD_BUDGET_S", 0.0)


@pytest.mark.parametrize("diag", [False, True])
@pytest.mark.parametrize("d", [3, 8])
def test_kernel_equals_plain_loop(d, diag):
    # 37 pairs: two full blocks of 16 lanes and a padded one
    m, S = _problem(d, 37, 5, d, diag)
    C = _kernels.confusion(m, S, diag=diag)
    assert C is not None and C.shape == (37, 5, 5)
    ref = np.array(
        [
            [[bc_loop(m[p, i], S[p, i], m[p, j], S[p, j]) for j in range(5)] for i in range(5)]
            for p in range(37)
        ]
    )
    np.testing.assert_allclose(C, ref, rtol=1e-11, atol=1e-300)
    np.testing.assert_array_equal(C, np.swapaxes(C, 1, 2))
    np.testing.assert_array_equal(np.diagonal(C, axis1=1, axis2=2), 1.0)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), P=st.integers(1, 40), K=st.integers(2, 7))
def test_kernel_equals_numpy_path(seed, P, K):
    m, S = _problem(seed, P, K, 3)
    C = _kernels.confusion(m, S)
    ref = _numpy_path(m, S)
    np.testing.assert_allclose(C, ref, rtol=1e-11, atol=1e-300)


def test_confusion_matrix_dispatches_large_problems_to_the_kernel(monkeypatch):
    calls = []
    real = _kernels.confusion

    def spy(*args, **kwargs):
        calls.append(kwargs.get("diag", False))
        return real(*args, **kwargs)

    monkeypatch.setattr(_kernels, "confusion", spy)
    m, S = _problem(1, 3, 4, 3)
    small = confusion_matrix(m, S)
    assert calls == []  # 18 class pairs: numpy's path, nothing to compile
    monkeypatch.setattr(_kernels, "MIN_MATRICES", 0)
    monkeypatch.setattr(_kernels, "COLD_BUDGET_S", 0.0)
    np.testing.assert_allclose(confusion_matrix(m, S), small, rtol=1e-11)
    diag = S * np.eye(3)
    ref = ex._confusion_pairs(m, np.diagonal(S, axis1=-2, axis2=-1), True)
    np.testing.assert_allclose(confusion_matrix(m, diag), ref, rtol=1e-11)
    assert calls == [False, True]


def test_a_kernel_is_loaded_only_once_numpy_would_take_long(monkeypatch):
    monkeypatch.setattr(_kernels, "_loaded", set())
    monkeypatch.setitem(_kernels._spent, "s", 0.0)
    # 1,000 x 60 classes in 8-D: numpy takes ~0.8 s, under the 1 s a first load is worth
    n = 1000 * 60 * 59 // 2
    assert not _kernels.wanted(n, 8)
    assert _kernels.wanted(n, 8)  # the second such ranking in this process: load it
    _kernels._spent["s"] = 0.0
    assert not _kernels.wanted(n, 8, diag=True)  # diagonal: ~0.18 s of numpy, not worth it
    assert _kernels.wanted(10**7, 8, diag=True)  # ~1 s: worth it
    _kernels._loaded.add((3, False))
    assert _kernels.wanted(_kernels.MIN_MATRICES, 3)  # already loaded: no budget needed
    assert not _kernels.wanted(_kernels.MIN_MATRICES - 1, 3)


def test_unwritable_cache_falls_back_to_one_temporary_folder(tmp_path, monkeypatch):
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("")
    monkeypatch.setenv("TACTICLI_CACHE", str(blocker))
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    _kernels._module.cache_clear()
    try:
        mod = _kernels._module(3, True)
        assert Path(mod.__file__).parent.parent == tmp_path / "tmp"
        m, S = _problem(5, 20, 3, 3, diag=True)
        ref = ex._confusion_pairs(m, np.diagonal(S, axis1=-2, axis2=-1), True)
        np.testing.assert_allclose(_kernels.confusion(m, S, diag=True), ref, rtol=1e-11)
    finally:
        _kernels._module.cache_clear()


def test_a_kernel_that_cannot_be_built_falls_back_to_numpy(monkeypatch, always_compiled):
    def broken(d, diag):
        raise OSError("no writable folder for the compiled kernels")

    monkeypatch.setattr(_kernels, "_module", broken)
    m, S = _problem(6, 30, 4, 3)
    with pytest.warns(RuntimeWarning, match="no writable folder"):
        C = confusion_matrix(m, S)
    ref = _numpy_path(m, S)
    np.testing.assert_allclose(C, ref, rtol=1e-12)
    assert not _kernels.wanted(10**9, 8)  # not tried again in this process


def test_threads_give_identical_results(monkeypatch):
    m, S = _problem(2, 70, 6, 3)
    monkeypatch.setenv("TACTICLI_THREADS", "1")
    one = _kernels.confusion(m, S)
    monkeypatch.setenv("TACTICLI_THREADS", "3")
    assert _kernels.threads() == 3
    np.testing.assert_array_equal(_kernels.confusion(m, S), one)


def test_not_positive_definite_is_an_input_error(always_compiled):
    m, S = _problem(3, 20, 4, 3)
    S[7, 2] = np.array([[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]])  # det < 0
    with pytest.raises(InputError, match="positive definite"):
        confusion_matrix(m, S)
    S[7, 2] = np.diag([-1.0, -1.0, 1.0])  # det > 0, but two negative pivots
    with pytest.raises(InputError, match="positive definite"):
        _kernels.confusion(m, S)


def test_determinants_out_of_float_range_fall_back_to_numpy(always_compiled):
    # variances of 1e-40 in 8-D: det = 1e-320, below the kernel's range; BC is scale invariant
    m, S = _problem(4, 17, 4, 8)
    tiny = 1e-20
    assert _kernels.confusion(m * tiny, S * tiny**2) is None
    np.testing.assert_allclose(
        confusion_matrix(m * tiny, S * tiny**2), _kernels.confusion(m, S), rtol=1e-9
    )


def test_disabled_by_environment(monkeypatch):
    monkeypatch.setenv("TACTICLI_NUMBA", "0")
    _kernels.available.cache_clear()
    assert not _kernels.available()
    assert not _kernels.wanted(10**9, 8)
    monkeypatch.delenv("TACTICLI_NUMBA")
    _kernels.available.cache_clear()
    assert _kernels.available() and _kernels.wanted(10**9, 8)
    assert not _kernels.wanted(10, 8) and not _kernels.wanted(10**9, 2)


def test_generated_source_is_cached_on_disk(tmp_path, monkeypatch):
    monkeypatch.setenv("TACTICLI_CACHE", str(tmp_path))
    _kernels._module.cache_clear()
    try:
        mod = _kernels._module(3, True)
        path = tmp_path / "kernels" / f"{mod.__name__.split('.')[-1]}.py"
        assert path.read_text() == _kernels.source(3, True)
        mtime = path.stat().st_mtime_ns
        _kernels._module.cache_clear()
        _kernels._module(3, True)
        assert path.stat().st_mtime_ns == mtime  # never rewritten: numba's cache stays valid
    finally:
        _kernels._module.cache_clear()
