"""Genome spaces: a flat float vector with per-gene [lo, hi] ranges, and the paper's mutation."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class GeneBlock:
    """A named run of genes sharing one range, e.g. ``GeneBlock("tau", 10, 1e-4, 1.0)``."""

    name: str
    size: int
    lo: float
    hi: float


@dataclass(frozen=True)
class BoxSpace:
    """Flat float genomes; gene ``g`` lives in ``[lo[g], hi[g]]``."""

    blocks: tuple[GeneBlock, ...]
    lo: np.ndarray = field(init=False, repr=False, compare=False)
    hi: np.ndarray = field(init=False, repr=False, compare=False)
    sd: np.ndarray = field(init=False, repr=False, compare=False)  # mutation: sqrt(hi - lo)

    def __post_init__(self) -> None:
        lo = np.concatenate([np.full(b.size, b.lo, dtype=np.float64) for b in self.blocks])
        hi = np.concatenate([np.full(b.size, b.hi, dtype=np.float64) for b in self.blocks])
        if np.any(hi <= lo):
            raise ValueError("every gene range needs lo < hi")
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)
        object.__setattr__(self, "sd", np.sqrt(hi - lo))

    @classmethod
    def of(cls, blocks: Sequence[GeneBlock]) -> BoxSpace:
        return cls(tuple(blocks))

    @property
    def size(self) -> int:
        return int(self.lo.size)

    def slices(self) -> dict[str, slice]:
        """Where each named block sits in the flat vector."""
        out: dict[str, slice] = {}
        start = 0
        for b in self.blocks:
            out[b.name] = slice(start, start + b.size)
            start += b.size
        return out

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(self.lo, self.hi)

    def mutate(self, genome: np.ndarray, rng: np.random.Generator, rate: float) -> np.ndarray:
        """Paper III-E: each gene with probability ``rate`` is redrawn from a Gaussian with
        mean = old value and *variance* = the gene's range (hi - lo), then clipped to range."""
        genome = np.asarray(genome, dtype=np.float64)
        mask = rng.random(genome.size) < rate
        # normal(genome, sd) draws the same standard normals and forms genome + sd * z with
        # the same two roundings, but its broadcasting of array parameters costs 4x as much
        noise = genome + self.sd * rng.standard_normal(genome.size)
        child = np.where(mask, noise, genome)
        # clip's values, without its wrapper's cost (a mutation per job, in the master)
        return np.minimum(np.maximum(child, self.lo), self.hi)

    def contains(self, genome: np.ndarray) -> bool:
        genome = np.asarray(genome)
        return genome.shape == self.lo.shape and bool(
            np.all(genome >= self.lo) and np.all(genome <= self.hi)
        )
