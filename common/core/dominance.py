"""Dominance (paper III-B) and the first front: the one home of the dominance rule.

Two rules, chosen per run (config key ``dominance``) and used alike by the front, by shaping
(success is decided among front members) and by stopping, so that a run with stopping takes
exactly the decisions of the run without it under either rule:

- ``strict`` (the paper): ``b`` dominates ``a`` iff ``b > a`` in *every* objective. Ties never
  dominate, so two members with equal fitness both stay on the front.
- ``pareto`` (the usual MOEA rule): ``b >= a`` in every objective and ``b > a`` in at least one.

:func:`dominates` is the only implementation; it broadcasts, so one call tests a point against
every row of a matrix (or every row against a point).
"""

from __future__ import annotations

import bisect
from collections.abc import Iterable

import numpy as np

STRICT = "strict"
PARETO = "pareto"
RULES = (STRICT, PARETO)


def check_rule(rule: str) -> str:
    if rule not in RULES:
        raise ValueError(f"dominance rule {rule!r} is not one of {', '.join(RULES)}")
    return rule


def dominates(b: np.ndarray, a: np.ndarray, rule: str = STRICT) -> np.ndarray:
    """Elementwise over the leading axes: does ``b`` dominate ``a`` (last axis: objectives)?

    ``b`` (F x K) against ``a`` (K) gives the mask of rows dominating ``a``; ``b`` (K) against
    ``a`` (F x K) the mask of rows ``b`` dominates; two vectors give a 0-d boolean.
    """
    # ufuncs rather than operators: they accept lists as well as arrays, without copies
    if rule == STRICT:
        return _over_objectives(np.greater(b, a), np.logical_and)
    return _over_objectives(np.greater_equal(b, a), np.logical_and) & _over_objectives(
        np.greater(b, a), np.logical_or
    )


def _over_objectives(mask: np.ndarray, op: np.ufunc) -> np.ndarray:
    """``op.reduce(mask, axis=-1)``: ``all`` or ``any`` over the objectives. Over a last axis
    of a few objectives numpy's reduction costs about 0.05 us per row; ``op`` over the
    columns costs one ufunc call per objective, a third of that for a front of 190 rows and 2
    objectives."""
    if mask.ndim == 0 or mask.shape[-1] == 0:
        return op.reduce(mask, axis=-1)
    out = mask[..., 0]
    for k in range(1, mask.shape[-1]):
        out = op(out, mask[..., k])
    return out


def any_dominates(rows: np.ndarray, point: np.ndarray, rule: str = STRICT) -> bool:
    """True iff some row of ``rows`` (F x K, F may be 0) dominates ``point``."""
    return rows.shape[0] > 0 and bool(dominates(rows, point, rule).any())


def non_dominated_mask(points: np.ndarray, rule: str = STRICT) -> np.ndarray:
    """Brute-force first-front filter: mask of rows no other row dominates. O(n^2)."""
    points = np.asarray(points, dtype=np.float64)
    if points.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    # beaten[i, j] is True iff row j dominates row i (a row never dominates itself)
    beaten = dominates(points[None, :, :], points[:, None, :], rule)
    return ~beaten.any(axis=1)


class Front:
    """Incrementally maintained first front over keyed fitness vectors.

    Insertion is O(|front|): a new point joins iff no member dominates it, and evicts the
    members it dominates. Because dominance is transitive, a point once dominated stays
    dominated by the front as long as members are only ever removed by being dominated; when a
    member must be removed otherwise, call :meth:`rebuild` over the survivors. Under the
    ``pareto`` rule two members with equal fitness both stay (neither dominates the other).
    """

    def __init__(self, rule: str = STRICT) -> None:
        self.rule = check_rule(rule)
        self._members: dict[int, np.ndarray] = {}
        self._cache: tuple[list[int], np.ndarray] | None = None  # sorted keys and matrix
        self._touched: set[int] = set()  # keys added, removed or replaced since the last drain

    def __setstate__(self, state: dict) -> None:
        # a front pickled before keys were tracked: count every member as changed
        self.__dict__.update(state)
        self.__dict__.setdefault("_touched", set(self._members))

    def __len__(self) -> int:
        return len(self._members)

    def __contains__(self, key: int) -> bool:
        return key in self._members

    def _sorted(self) -> tuple[list[int], np.ndarray]:
        # the master asks for these once per job; joins and removals update them, a rebuild
        # drops them
        if self._cache is None:
            keys = sorted(self._members)
            matrix = np.array([self._members[k] for k in keys]) if keys else np.zeros((0, 0))
            self._cache = (keys, _frozen(matrix))
        return self._cache

    def sorted_keys(self) -> list[int]:
        """Member keys in ascending order: the canonical order for random choices."""
        return list(self._sorted()[0])

    def fitness_of(self, key: int) -> np.ndarray:
        return self._members[key]

    def matrix(self) -> np.ndarray:
        """Members' fitness as an F x K array in key order (empty 0 x 0 when empty). Read-only:
        the front shares it (a job's bar, the published front) until it next changes."""
        return self._sorted()[1]

    def is_dominated(self, f: np.ndarray) -> bool:
        return any_dominates(self._sorted()[1], f, self.rule)

    def insert(self, key: int, f: np.ndarray) -> tuple[bool, list[int]]:
        """Offer a fully evaluated point. Returns (joined, evicted keys)."""
        f = np.asarray(f, dtype=np.float64)
        if self.is_dominated(f):
            return False, []
        keys, matrix = self._sorted()
        gone = np.flatnonzero(dominates(f, matrix, self.rule)).tolist() if keys else []
        evicted = [keys[i] for i in gone]
        for k in evicted:
            del self._members[k]
        if key in self._members:  # a member offered again: its old row goes
            gone.append(bisect.bisect_left(keys, key))
        self._members[key] = f
        self._cache = _with_row(*_without_rows(keys, matrix, gone), key, f)
        self._touched.update(evicted)
        self._touched.add(key)
        return True, evicted

    def remove(self, key: int) -> None:
        if self._members.pop(key, None) is not None:
            if self._cache is not None:
                keys, matrix = self._cache
                self._cache = _without_rows(keys, matrix, [bisect.bisect_left(keys, key)])
            self._touched.add(key)

    def drain_touched(self) -> set[int]:
        """The keys whose membership or fitness may have changed since the last call."""
        touched, self._touched = self._touched, set()
        return touched

    def rebuild(self, points: Iterable[tuple[int, np.ndarray]]) -> None:
        """Replace the front by the non-dominated subset of ``points``."""
        items = [(k, np.asarray(f, dtype=np.float64)) for k, f in points]
        self._touched.update(self._members)
        self._touched.update(k for k, _ in items)
        self._members = {}
        self._cache = None
        if not items:
            return
        mask = non_dominated_mask(np.vstack([f for _, f in items]), self.rule)
        self._members = {k: f for (k, f), keep in zip(items, mask, strict=True) if keep}


def _without_rows(
    keys: list[int], matrix: np.ndarray, gone: list[int]
) -> tuple[list[int], np.ndarray]:
    """The sorted keys and matrix without the rows at the positions ``gone``."""
    keys = list(keys)
    if not gone:
        return keys, matrix
    if len(gone) == 1:  # the usual change: two slices cost a fifth of a boolean index
        at = gone[0]
        del keys[at]
        return keys, _frozen(np.concatenate((matrix[:at], matrix[at + 1 :])))
    keep = np.ones(len(keys), dtype=bool)
    keep[gone] = False
    for i in sorted(gone, reverse=True):
        del keys[i]
    return keys, _frozen(matrix[keep])


def _with_row(
    keys: list[int], matrix: np.ndarray, key: int, f: np.ndarray
) -> tuple[list[int], np.ndarray]:
    """The sorted keys and matrix with ``f`` in ``key``'s place (``key`` not among them;
    ``keys`` is a fresh list from :func:`_without_rows`, extended in place).

    With :func:`_without_rows`, a change to the front costs a copy of its matrix, not a
    rebuild from every member: the master changes the front about once per job when most of
    the population is on it."""
    if not keys:
        return [key], _frozen(f[None, :].copy())
    at = bisect.bisect_left(keys, key)
    keys.insert(at, key)
    return keys, _frozen(np.concatenate((matrix[:at], f[None, :], matrix[at:])))


def _frozen(matrix: np.ndarray) -> np.ndarray:
    """``matrix``, read-only: the front hands it out without a copy."""
    matrix.flags.writeable = False
    return matrix
