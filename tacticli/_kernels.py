"""Compiled Bhattacharyya terms for full covariances (optional; needs numba: ``tacticli[fast]``).

:func:`confusion` factorises Σ_i + Σ_j for every class pair of every belief pair, the cost that
dominates ranking many pairs with full covariances (P K²/2 small SPD matrices). numpy's version in
:mod:`tacticli.explore` streams every elimination step through memory; this one keeps one matrix
per SIMD lane in registers.

Why generated source: LLVM vectorises the loop over lanes only when its body is straight-line
code, so each dimension d gets its own unrolled LDLᵀ elimination, written to
``<cache_dir>/kernels`` and compiled once by numba, which keeps the machine code on disk beside it
(numba's cache files are pickles: the folder must be this user's alone, and only files tacticli
recorded writing are loaded, see :func:`_kernel_folder` and :func:`_prune`).
Lanes are blocks of :data:`LANES` pairs; every (i, j) block is first copied into one
scratch buffer, so all loads and stores of the hot loop sit at constant offsets from one pointer
and LLVM needs no run-time alias checks (with dozens of pointers it gives up vectorising).

Set ``TACTICLI_NUMBA=0`` to force the numpy path.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.util
import itertools
import json
import os
import sys
import tempfile
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from tacticli.errors import InputError, TacticliError
from tacticli.fileio import write_atomic
from tacticli.paths import cache_dir, private_dir

LANES = 16  # pairs per SIMD block (fastest of 16/32/64/256 for d = 8 on AVX2 and AVX-512)
MAX_DIM = 12  # larger d: compile time grows as d³ and numpy's per-op cost is amortised anyway
MIN_MATRICES = 8192  # below this many class-pair matrices numpy is as fast and compiles nothing
# Loading numba and the cached kernel costs ~0.5 s per process (compiling, once per machine,
# 3-10 s): worth it only once numpy would spend about that long. The estimates are numpy's
# seconds per class-pair matrix on a 2023 x86 core; only their order of magnitude matters.
COLD_BUDGET_S = 1.0
NUMPY_S_FULL = 0.86e-9  # x d³
NUMPY_S_DIAG = 12.8e-9  # x d

_loaded: set[tuple[int, bool]] = set()  # kernels imported into this process
_spent = {"s": 0.0}  # estimated numpy seconds of confusion work, while no kernel was loaded
_broken: dict[str, str | None] = {"why": None}  # set when a kernel failed to build
_pending: dict[str, Path] = {}  # kernel modules whose cache files are not yet recorded


def threads() -> int:
    """Threads for one confusion computation: ``TACTICLI_THREADS``, else the usable cores."""
    env = os.environ.get("TACTICLI_THREADS", "").strip()
    if env.isdigit() and int(env) > 0:
        return int(env)
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


@functools.cache
def available() -> bool:
    """True when numba imports and ``TACTICLI_NUMBA`` is not ``0``."""
    if os.environ.get("TACTICLI_NUMBA", "1").strip() in ("0", "false", "no", "off"):
        return False
    try:
        import numba  # noqa: F401
    except Exception as exc:  # a numba built for another numpy raises ImportError or worse
        warnings.warn(f"tacticli: numba unusable ({exc}); using numpy", RuntimeWarning, 2)
        return False
    return True


def wanted(n_matrices: int, d: int, diag: bool = False) -> bool:
    """Whether :func:`confusion` should serve a problem of ``n_matrices`` class pairs in d-D.

    A kernel not yet loaded in this process is loaded only once the numpy work it replaces
    (this problem's and the earlier ones') reaches :data:`COLD_BUDGET_S`: a one-off ranking
    of a few thousand pairs never waits for numba, a long replay or a huge ranking does.
    """
    if not (3 <= d <= MAX_DIM) or n_matrices < MIN_MATRICES or _broken["why"]:
        return False
    if (d, diag) not in _loaded:
        _spent["s"] += n_matrices * (d * NUMPY_S_DIAG if diag else d**3 * NUMPY_S_FULL)
        if _spent["s"] < COLD_BUDGET_S:
            return False
    return available()


def _packed_index(d: int, diag: bool = False) -> dict[tuple[int, int], int]:
    """Packed position of each stored entry (row, col): column-major lower triangle, or the
    diagonal only."""
    if diag:
        return {(r, r): r for r in range(d)}
    out, t = {}, 0
    for j in range(d):
        for i in range(j, d):
            out[i, j] = t
            t += 1
    return out


def _eliminate_lines(d: int, ind: str, with_vector: bool, diag: bool) -> list[str]:
    """Unrolled LDLᵀ of packed ``a0..``: ``det``, and either ``q`` (vᵀA⁻¹v, by forward
    substitution of ``v0..``) or ``mn`` (the smallest pivot: positive iff A is definite).
    A diagonal matrix is its own pivots."""
    idx = _packed_index(d, diag)
    lines = [f"{ind}det = 1.0", f"{ind}q = 0.0" if with_vector else f"{ind}mn = a0"]
    for j in range(d):
        piv = f"a{idx[j, j]}"
        lines += [f"{ind}det *= {piv}", f"{ind}iv = 1.0 / {piv}"]
        if not with_vector:
            lines.append(f"{ind}mn = min(mn, {piv})")
        else:
            lines += [f"{ind}g = v{j} * iv", f"{ind}q += v{j} * g"]
        if diag:
            continue
        if with_vector:
            lines += [f"{ind}v{r} -= a{idx[r, j]} * g" for r in range(j + 1, d)]
        for c in range(j + 1, d):
            lines.append(f"{ind}f = a{idx[c, j]} * iv")
            lines += [f"{ind}a{idx[r, c]} -= a{idx[r, j]} * f" for r in range(c, d)]
    return lines


def source(d: int, diag: bool = False, lanes: int = LANES) -> str:
    """Python source of the kernels for dimension ``d`` (see the module docstring); ``diag``
    stores and factorises diagonal covariances only.

    ``own_det(S, do, mo, nw)``: S (blocks, K, T, lanes) packed lower triangles; det Σ_k into
    do and its smallest pivot into mo, both (blocks, K, lanes).
    ``pair_bc(m, S, rq, E, F, nw)``: m (blocks, K, d, lanes) means, rq (blocks, K, lanes) the
    fourth roots of det Σ_k; fills E and F (blocks, K, K, lanes) so that
    BC = exp(E) F = exp(-Δᵀ(Σ_i+Σ_j)⁻¹Δ/4) · 2^(d/2) (det Σ_i det Σ_j)^¼ / det(Σ_i+Σ_j)^½
    (numpy's vectorised exp does the rest; no logarithm needed) and returns how many
    det(Σ_i+Σ_j) left (1e-280, 1e280).
    ``pack(S, rows, cols, out, nw)``: (P, K, d, d) -> (blocks, K, T, lanes), padding with
    identity matrices; ``pack_means(m, out, nw)``: (P, K, d) -> (blocks, K, d, lanes), zeros.
    ``nw`` is ``lanes``, passed at run time on purpose: LLVM fully unrolls a short loop of
    constant length and then does not vectorise it.
    """
    W, T = lanes, len(_packed_index(d, diag))
    ind = " " * 16
    body = [f"{ind}a{t} = buf[{t * W} + b]" for t in range(T)]
    vec = [f"{ind}v{r} = buf[{(T + r) * W} + b]" for r in range(d)]
    lines = [
        f'"""Generated by tacticli._kernels: d = {d}, diag = {diag}, {W} lanes. Do not edit."""',
        "import math",
        "",
        "import numpy as np",
        "from numba import njit",
        "",
        "",
        '@njit(nogil=True, error_model="numpy")',
        "def pair_bc(m, S, rq, E, F, nw):",
        "    nblk, K = m.shape[0], m.shape[1]",
        "    for blk in range(nblk):",
        "        for k in range(K):",
        "            for b in range(nw):",
        "                E[blk, k, k, b] = 0.0",
        "                F[blk, k, k, b] = 1.0",
        "    m = m.ravel()",
        "    S = S.ravel()",
        "    rq = rq.ravel()",
        "    E = E.ravel()",
        "    F = F.ravel()",
        f"    buf = np.empty({(T + d + 4) * W})",
        "    bad = 0",
        "    for blk in range(nblk):",
        "        for i in range(K - 1):",
        f"            si = (blk * K + i) * {T * W}",
        f"            mi = (blk * K + i) * {d * W}",
        f"            ri = (blk * K + i) * {W}",
        "            for j in range(i + 1, K):",
        f"                sj = (blk * K + j) * {T * W}",
        f"                mj = (blk * K + j) * {d * W}",
        f"                rj = (blk * K + j) * {W}",
        f"                for k in range({T * W}):",
        "                    buf[k] = S[si + k] + S[sj + k]",
        f"                for k in range({d * W}):",
        f"                    buf[{T * W} + k] = m[mi + k] - m[mj + k]",
        f"                for k in range({W}):",
        f"                    buf[{(T + d) * W} + k] = rq[ri + k] * rq[rj + k]",
        "                for b in range(nw):",
        *[" " * 4 + s for s in body + vec + _eliminate_lines(d, ind, True, diag)],
        "                    bad += 0 if (det > 1e-280 and det < 1e280) else 1",
        f"                    buf[{(T + d + 1) * W} + b] = -0.25 * q",
        f"                    f = {2.0 ** (d / 2)!r} * buf[{(T + d) * W} + b]",
        f"                    buf[{(T + d + 2) * W} + b] = f / math.sqrt(det)",
        "                o = ((blk * K + i) * K + j) * nw",
        "                t = ((blk * K + j) * K + i) * nw",
        "                for b in range(nw):",
        f"                    E[o + b] = buf[{(T + d + 1) * W} + b]",
        "                for b in range(nw):",
        f"                    E[t + b] = buf[{(T + d + 1) * W} + b]",
        "                for b in range(nw):",
        f"                    F[o + b] = buf[{(T + d + 2) * W} + b]",
        "                for b in range(nw):",
        f"                    F[t + b] = buf[{(T + d + 2) * W} + b]",
        "    return bad",
        "",
        "",
        '@njit(nogil=True, error_model="numpy")',
        "def own_det(S, do, mo, nw):",
        "    nblk, K = S.shape[0], S.shape[1]",
        "    S = S.ravel()",
        "    do = do.ravel()",
        "    mo = mo.ravel()",
        f"    buf = np.empty({(T + 2) * W})",
        "    for n in range(nblk * K):",
        f"        s = n * {T * W}",
        f"        for k in range({T * W}):",
        "            buf[k] = S[s + k]",
        "        for b in range(nw):",
        *[s[4:] for s in body + _eliminate_lines(d, ind, False, diag)],
        f"            buf[{T * W} + b] = det",
        f"            buf[{(T + 1) * W} + b] = mn",
        f"        for b in range({W}):",
        f"            do[n * {W} + b] = buf[{T * W} + b]",
        f"            mo[n * {W} + b] = buf[{(T + 1) * W} + b]",
        "",
        "",
        "@njit(nogil=True)",
        "def pack(S, rows, cols, out, nw):",
        "    P = S.shape[0]",
        "    nblk, K, T = out.shape[0], out.shape[1], out.shape[2]",
        "    for blk in range(nblk):",
        "        for b in range(nw):",
        "            p = blk * nw + b",
        "            for k in range(K):",
        "                for t in range(T):",
        "                    r, c = rows[t], cols[t]",
        "                    if p < P:",
        "                        out[blk, k, t, b] = S[p, k, r, c]",
        "                    else:",
        "                        out[blk, k, t, b] = 1.0 if r == c else 0.0",
        "",
        "",
        "@njit(nogil=True)",
        "def pack_means(m, out, nw):",
        "    P = m.shape[0]",
        "    nblk, K, d = out.shape[0], out.shape[1], out.shape[2]",
        "    for blk in range(nblk):",
        "        for b in range(nw):",
        "            p = blk * nw + b",
        "            for k in range(K):",
        "                for r in range(d):",
        "                    out[blk, k, r, b] = m[p, k, r] if p < P else 0.0",
        "",
    ]
    return "\n".join(lines)


def _write_once(path: Path, text: str) -> None:
    # never rewrite an existing file: numba's disk cache is keyed on its modification time
    if path.is_file() and not path.is_symlink() and path.read_text() == text:
        return
    # atomic: parallel workers never import a half-written file
    write_atomic(path, lambda fh: fh.write(text), binary=False)


def _kernel_folder() -> Path | None:
    """The per-user folder for kernel sources and numba's cache, or None (no disk cache).

    ``$TACTICLI_CACHE/kernels``, else ``<tmp>/tacticli-<uid>``; each is used only if this user
    owns it and nobody else may write to it (:func:`tacticli.paths.private_dir`), with the same
    check on its ``__pycache__``: numba's cache files are pickles, so whoever can write them can
    run code in tacticli's process.
    """
    user = getattr(os, "getuid", lambda: "user")()
    problems = []
    for folder in (cache_dir() / "kernels", Path(tempfile.gettempdir()) / f"tacticli-{user}"):
        try:
            private_dir(folder)
            private_dir(folder / "__pycache__")
            return folder
        except TacticliError as exc:
            problems.append(str(exc))
    warnings.warn(
        "tacticli: no private folder for compiled kernels (" + "; ".join(problems) + "); "
        "compiling in memory, without a disk cache",
        RuntimeWarning,
        3,
    )
    return None


def _manifest(folder: Path, name: str) -> Path:
    return folder / f"{name}.trusted.json"


def _cache_files(folder: Path, name: str) -> list[Path]:
    return sorted((folder / "__pycache__").glob(f"{name}.*"))


def _prune(folder: Path, name: str) -> None:
    """Delete the numba cache files of ``name`` that tacticli did not record writing."""
    try:
        trusted = json.loads(_manifest(folder, name).read_text())
        if not isinstance(trusted, dict):
            trusted = {}
    except (OSError, ValueError):
        trusted = {}
    removed = 0
    for f in _cache_files(folder, name):
        ok = f.is_file() and not f.is_symlink() and trusted.get(f.name) == _digest(f)
        if not ok:
            f.unlink(missing_ok=True)
            removed += 1
    if removed:
        warnings.warn(
            f"tacticli: removed {removed} compiled-kernel cache file(s) in {folder} that "
            "tacticli did not write; recompiling",
            RuntimeWarning,
            3,
        )


def _record(folder: Path, name: str) -> None:
    """Remember the numba cache files of ``name`` as tacticli's own (after numba wrote them)."""
    doc = {f.name: _digest(f) for f in _cache_files(folder, name) if f.is_file()}
    text = json.dumps(doc, indent=1, sort_keys=True)
    with contextlib.suppress(OSError):
        write_atomic(_manifest(folder, name), lambda fh: fh.write(text), binary=False)


def _digest(path: Path) -> str:
    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def _pin_cache(module: ModuleType) -> bool:
    """Give each kernel of ``module`` numba's disk cache in its own ``__pycache__`` only.

    The source is generated with ``cache=False`` and caching is switched on here with one
    locator: the in-tree one. numba's default list would also read ``$NUMBA_CACHE_DIR`` and
    the user-wide cache, folders tacticli has not checked.
    """
    try:
        from numba.core import caching

        if numba_config().CACHE_LOCATOR_CLASSES:
            return False  # the user replaced numba's locators: leave caching off

        class _Impl(caching.CompileResultCacheImpl):
            _locator_classes = [caching.InTreeCacheLocator]  # noqa: RUF012 - numba's API

        class _Cache(caching.FunctionCache):
            _impl_class = _Impl

        for fn in vars(module).values():
            if hasattr(fn, "py_func") and hasattr(fn, "_cache"):
                fn._cache = _Cache(fn.py_func)
        return True
    except Exception:  # another numba's internals: no disk cache rather than an unchecked one
        return False


def numba_config() -> Any:
    from numba.core import config

    return config


@functools.cache
def _module(d: int, diag: bool) -> ModuleType:
    text = source(d, diag)
    digest = hashlib.sha1(text.encode()).hexdigest()[:10]
    name = f"bc_{'diag' if diag else 'full'}{d}_{digest}"
    folder = _kernel_folder()
    modname = f"tacticli_kernels.{name}"
    if folder is None:
        module = ModuleType(modname)
        exec(compile(text, f"<tacticli kernel {name}>", "exec"), module.__dict__)  # our source
    else:
        path = folder / f"{name}.py"
        _write_once(path, text)
        _prune(folder, name)
        spec = importlib.util.spec_from_file_location(modname, path)
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module
        spec.loader.exec_module(module)
        if _pin_cache(module):
            _pending[name] = folder
    module.__dict__["_tacticli_name"] = name
    _loaded.add((d, diag))
    return module


def confusion(means: np.ndarray, covs: np.ndarray, diag: bool = False) -> np.ndarray | None:
    """Bhattacharyya confusion Ψ (P, K, K) of K Gaussian classes per pair, compiled.

    ``means`` (P, K, d), ``covs`` (P, K, d, d); ``diag`` reads (and trusts) only their
    diagonals. Returns None when a determinant leaves float
    range (numpy's path rescales and sums log pivots instead). Raises :class:`InputError` if a
    covariance is not definite; when every Σ_k is, so is every Σ_i + Σ_j.
    """
    P, K, d = means.shape
    try:
        mod = _module(d, diag)
    except Exception as exc:  # no writable folder, a compiler error: numpy still answers
        warnings.warn(f"tacticli: compiled kernel unusable ({exc}); using numpy", RuntimeWarning, 2)
        _broken["why"] = str(exc)  # for the rest of this process
        return None
    nblk = -(-P // LANES)
    rows, cols = np.asarray(list(_packed_index(d, diag))).T  # dicts keep insertion order
    S = np.empty((nblk, K, len(rows), LANES))
    mod.pack(np.ascontiguousarray(covs, dtype=float), rows, cols, S, LANES)
    m = np.empty((nblk, K, d, LANES))
    mod.pack_means(np.ascontiguousarray(means, dtype=float), m, LANES)
    own = np.empty((nblk, K, LANES))
    own_min = np.empty_like(own)
    mod.own_det(S, own, own_min, LANES)
    if not np.all(own_min > 0):
        raise InputError("covariance matrices must be symmetric positive definite", field="covs")
    if not np.all((own > 1e-280) & (own < 1e280)):
        return None
    E = np.empty((nblk, K, K, LANES))
    F = np.empty_like(E)
    rq = np.sqrt(np.sqrt(own))
    C = np.empty((nblk * LANES, K, K))

    def part(s: slice) -> int:
        bad = mod.pair_bc(m[s], S[s], rq[s], E[s], F[s], LANES)
        e = np.exp(E[s], out=E[s])
        e *= F[s]
        np.minimum(e, 1.0, out=e)
        C[s.start * LANES : s.stop * LANES] = e.transpose(0, 3, 1, 2).reshape(-1, K, K)
        return int(bad)

    # the kernels and numpy's ufuncs release the GIL: threads share the blocks, copying nothing
    cuts = np.linspace(0, nblk, min(threads(), nblk) + 1).astype(int)
    parts = [slice(a, b) for a, b in itertools.pairwise(cuts) if b > a]
    if len(parts) == 1:
        bad = part(parts[0])
    else:
        with ThreadPoolExecutor(len(parts)) as pool:
            bad = sum(pool.map(part, parts))
    name = mod.__dict__.get("_tacticli_name")
    if name in _pending:  # numba compiled (and cached) every kernel of the module by now
        _record(_pending.pop(name), name)
    return None if bad else C[:P]
