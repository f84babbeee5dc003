from __future__ import annotations

import numpy as np
from evo_iupg.common.core.genome import BoxSpace, GeneBlock
from hypothesis import given, settings
from hypothesis import strategies as st

SPACE = BoxSpace.of(
    [GeneBlock("tau", 10, 1e-4, 1.0), GeneBlock("w", 30, -16.0, 16.0), GeneBlock("th", 5, -4, 4)]
)


@given(st.integers(0, 2**32 - 1), st.floats(0.0, 1.0))
@settings(max_examples=200, deadline=None)
def test_mutation_stays_in_range(seed, rate):
    rng = np.random.default_rng(seed)
    genome = SPACE.sample(rng)
    assert SPACE.contains(genome)
    for _ in range(5):
        genome = SPACE.mutate(genome, rng, rate)
        assert SPACE.contains(genome)


def test_mutation_rate_zero_is_identity_and_one_changes_most_genes():
    rng = np.random.default_rng(1)
    genome = SPACE.sample(rng)
    assert np.array_equal(SPACE.mutate(genome, rng, 0.0), genome)
    changed = np.mean(SPACE.mutate(genome, rng, 1.0) != genome)
    assert changed > 0.9


def test_mutation_variance_is_the_gene_range():
    # unclipped draws around the middle of a wide range: std should be sqrt(hi - lo)
    space = BoxSpace.of([GeneBlock("g", 20000, -1000.0, 1000.0)])
    rng = np.random.default_rng(3)
    child = space.mutate(np.zeros(20000), rng, 1.0)
    assert abs(np.std(child) - np.sqrt(2000.0)) < 0.03 * np.sqrt(2000.0)


def test_same_seed_same_mutations():
    g = SPACE.sample(np.random.default_rng(0))
    a = SPACE.mutate(g, np.random.default_rng(5), 0.05)
    b = SPACE.mutate(g, np.random.default_rng(5), 0.05)
    assert np.array_equal(a, b)


@given(st.integers(0, 2**32 - 1), st.floats(0.0, 1.0))
@settings(max_examples=100, deadline=None)
def test_mutation_is_the_papers_gaussian_draw_for_draw(seed, rate):
    # the definition, written with the distribution's own parameters: the same stream of
    # draws and the same child bit for bit (runs of before stay reproducible)
    genome = SPACE.sample(np.random.default_rng(seed))
    reference_rng, rng = np.random.default_rng(seed + 1), np.random.default_rng(seed + 1)
    mask = reference_rng.random(SPACE.size) < rate
    drawn = reference_rng.normal(genome, np.sqrt(SPACE.hi - SPACE.lo))
    expected = np.clip(np.where(mask, drawn, genome), SPACE.lo, SPACE.hi)
    assert np.array_equal(SPACE.mutate(genome, rng, rate), expected)
    assert reference_rng.random() == rng.random()  # both generators drew as much
