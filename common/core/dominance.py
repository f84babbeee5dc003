"""Strict Pareto dominance (paper III-B) and the first front.

``b`` dominates ``a`` iff ``b > a`` in *every* objective. Strictness matters: ties never
dominate, so two members with equal fitness both stay on the front.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from evo_iupg.common.core.bound import rounding_guard


def dominates(b: np.ndarray, a: np.ndarray) -> bool:
    """True iff ``b`` is strictly greater than ``a`` in every objective."""
    return bool(np.all(np.asarray(b) > np.asarray(a)))


def dominated_by_any(u: np.ndarray, bar: np.ndarray) -> bool:
    """True iff some row of ``bar`` (F x K) strictly dominates ``u`` with the rounding guard.

    Used for stopping decisions: ``u`` is an optimistic bound, so the guard only ever makes a
    stop *less* likely, never unsafe.
    """
    if bar.shape[0] == 0:
        return False
    guarded = u + np.array([rounding_guard(float(x)) for x in u])
    return bool(np.any(np.all(bar > guarded, axis=1)))


def non_dominated_mask(points: np.ndarray) -> np.ndarray:
    """Brute-force first-front filter: mask of rows no other row strictly dominates. O(n^2)."""
    points = np.asarray(points, dtype=np.float64)
    n = points.shape[0]
    if n == 0:
        return np.zeros(0, dtype=bool)
    # greater[i, j] is True iff row j dominates row i
    greater = np.all(points[None, :, :] > points[:, None, :], axis=2)
    return ~greater.any(axis=1)


class Front:
    """Incrementally maintained first front over keyed fitness vectors.

    Insertion is O(|front|): a new point joins iff no member dominates it, and evicts the
    members it dominates. Because dominance is transitive, a point once dominated stays
    dominated by the front as long as members are only ever removed by being dominated; when a
    member must be removed otherwise, call :meth:`rebuild` over the survivors.
    """

    def __init__(self) -> None:
        self._members: dict[int, np.ndarray] = {}
        self._cache: tuple[list[int], np.ndarray] | None = None  # sorted keys and matrix

    def __len__(self) -> int:
        return len(self._members)

    def __contains__(self, key: int) -> bool:
        return key in self._members

    def _sorted(self) -> tuple[list[int], np.ndarray]:
        # the master asks for these once per job; members change far less often
        if self._cache is None:
            keys = sorted(self._members)
            matrix = np.vstack([self._members[k] for k in keys]) if keys else np.zeros((0, 0))
            self._cache = (keys, matrix)
        return self._cache

    def sorted_keys(self) -> list[int]:
        """Member keys in ascending order: the canonical order for random choices."""
        return list(self._sorted()[0])

    def fitness_of(self, key: int) -> np.ndarray:
        return self._members[key]

    def matrix(self) -> np.ndarray:
        """Members' fitness as an F x K array in key order (empty 0 x 0 when empty)."""
        return self._sorted()[1].copy()

    def is_dominated(self, f: np.ndarray) -> bool:
        keys, matrix = self._sorted()
        return bool(keys) and bool(np.any(np.all(matrix > f, axis=1)))

    def insert(self, key: int, f: np.ndarray) -> tuple[bool, list[int]]:
        """Offer a fully evaluated point. Returns (joined, evicted keys)."""
        f = np.asarray(f, dtype=np.float64)
        if self.is_dominated(f):
            return False, []
        keys, matrix = self._sorted()
        evicted = (
            [k for k, gone in zip(keys, np.all(f > matrix, axis=1), strict=True) if gone]
            if keys
            else []
        )
        for k in evicted:
            del self._members[k]
        self._members[key] = f
        self._cache = None
        return True, evicted

    def remove(self, key: int) -> None:
        if self._members.pop(key, None) is not None:
            self._cache = None

    def rebuild(self, points: Iterable[tuple[int, np.ndarray]]) -> None:
        """Replace the front by the non-dominated subset of ``points``."""
        items = [(k, np.asarray(f, dtype=np.float64)) for k, f in points]
        self._members = {}
        self._cache = None
        if not items:
            return
        mask = non_dominated_mask(np.vstack([f for _, f in items]))
        self._members = {k: f for (k, f), keep in zip(items, mask, strict=True) if keep}
