"""The Pareto front of many candidates (:func:`pareto_front`), for :mod:`p3dof.sizing.design`: the
rows of an objectives table that no other row beats on every objective.

A numpy block scan, a sieve by weighted-sum maximisers that drops most dominated rows of a large
table first, and, with numba installed (``pip install 'p3dof[fast]'``), a compiled scan of the rest;
all three give the same mask (``tests/solvers/test_fast_paths.py`` checks them against brute force).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

__all__ = ["pareto_front"]


def pareto_front(values: np.ndarray, senses: Sequence[int], block: int = 512) -> np.ndarray:
    """Mask of the rows of ``values`` (N, k) that no other row dominates (at least as good on every
    column, better on one), with ``senses`` +1 (maximise) / -1 (minimise) per column; rows with a
    NaN are never on the front.

    Rows are taken in descending lexicographic order (a row can only be dominated by one before it)
    ``block`` at a time, each block checked against the front so far and against itself (domination
    is transitive, so checking against the front is checking against all earlier rows): O(N x front).
    Above ``4 * block`` rows a sieve drops most dominated rows first (:func:`_sieve`), and with numba
    installed a compiled loop does the rest (:func:`_compiled_front`): a small front over a million
    rows takes seconds; a front of half of them (six objectives) minutes (hours in numpy)."""
    v = np.asarray(values, float) * np.asarray(senses, float)  # all maximised
    ok = np.isfinite(v).all(axis=1)
    front = np.zeros(len(v), bool)
    idx = np.flatnonzero(ok)
    if not len(idx):
        return front
    if len(idx) > 4 * block:
        idx = idx[_sieve(v[idx])]
    w = v[idx]
    order = np.lexsort(tuple(-w[:, j] for j in range(w.shape[1] - 1, -1, -1)))
    w = w[order]
    kernel = _compiled_front() if len(w) > 4 * block else None
    if kernel is not None:
        front[idx[order[kernel(np.ascontiguousarray(w))]]] = True
        return front
    kept: list[np.ndarray] = []
    F = np.empty((0, w.shape[1]))
    for s0 in range(0, len(w), block):
        blk = w[s0 : s0 + block]
        dom = np.zeros(len(blk), bool)
        if len(F):
            for f0 in range(0, len(F), 4096):
                Fc = F[f0 : f0 + 4096]
                ge = (Fc[None, :, :] >= blk[:, None, :]).all(axis=2)
                gt = (Fc[None, :, :] > blk[:, None, :]).any(axis=2)
                dom |= (ge & gt).any(axis=1)
        live = np.flatnonzero(~dom)  # within the block, only rows the front left (transitivity again)
        sub = blk[live]
        ge = (sub[None, :, :] >= sub[:, None, :]).all(axis=2)
        gt = (sub[None, :, :] > sub[:, None, :]).any(axis=2)
        dom[live[(ge & gt).any(axis=1)]] = True
        keep = ~dom
        kept.append(order[s0 : s0 + block][keep])
        F = np.concatenate([F, blk[keep]])
    front[idx[np.concatenate(kept)]] = True
    return front


_KERNEL: list[Callable[[np.ndarray], np.ndarray] | None] = []


def _compiled_front() -> Callable[[np.ndarray], np.ndarray] | None:
    """The front of rows sorted in descending lexicographic order, compiled with numba where it is
    installed (``pip install 'p3dof[fast]'``), else None (the numpy blocks run). The same rule as
    the numpy path — each row against the front so far, leaving a front row at the first column
    where it is worse (usually the first or second) — so the same mask; a large front (half of a
    million candidates over six objectives) takes minutes instead of hours."""
    if not _KERNEL:
        try:
            import numba
        except ImportError:
            _KERNEL.append(None)
        else:

            def front_sorted(w: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
                n, k = w.shape
                keep = np.empty(n, np.int64)
                F = np.empty((n, k))  # the front so far, contiguous (a sequential scan)
                nf = 0
                for i in range(n):
                    dominated = False
                    for j in range(nf):
                        gt = False
                        ge = True
                        for c in range(k):
                            a, b = F[j, c], w[i, c]
                            if a < b:
                                ge = False
                                break
                            if a > b:
                                gt = True
                        if ge and gt:
                            dominated = True
                            break
                    if not dominated:
                        keep[nf] = i
                        F[nf] = w[i]
                        nf += 1
                return keep[:nf]

            _KERNEL.append(numba.njit(cache=False, nogil=True)(front_sorted))
    return _KERNEL[0]


def _sieve(v: np.ndarray, passes: int = 64) -> np.ndarray:
    """Indices of the rows of ``v`` (N, k, all maximised, finite) that survive elimination by a few
    rows known to be on the front: the maximiser of a strictly positive weighted sum is never
    dominated, and whatever it dominates is off the front (and so is whatever that dominates), so
    the front of the survivors is the front of all. Each pass costs O(N k)."""
    span = v.max(axis=0) - v.min(axis=0)
    u = (v - v.min(axis=0)) / np.where(span > 0, span, 1.0)
    rng = np.random.default_rng(0)
    alive = np.ones(len(v), bool)
    for i in range(passes):
        wts = np.full(v.shape[1], 1.0) if i == 0 else rng.dirichlet(np.ones(v.shape[1])) + 1e-3
        live = np.flatnonzero(alive)
        s = live[int(np.argmax(u[live] @ wts))]
        dom = (v[live] <= v[s]).all(axis=1) & (v[live] < v[s]).any(axis=1)
        alive[live[dom]] = False
    return np.flatnonzero(alive)
