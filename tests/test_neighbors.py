"""The Verlet list against its brute-force oracle."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from refdem.model.neighbors import VerletList, brute_force_pairs


@given(seed=st.integers(0, 10 ** 6), n=st.integers(0, 300), groups=st.integers(1, 4))
def test_build_equals_brute_force(seed, n, groups):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-0.03, 0.03, (n, 3))
    group = rng.integers(0, groups, n)
    nl = VerletList(0.006, 0.0015, 0.2)
    np.testing.assert_array_equal(nl.build(pos, group), brute_force_pairs(pos, group, 0.0075))


def test_list_stays_complete_until_rebuild():
    """Moving particles: every touching pair is always among the candidates."""
    rng = np.random.default_rng(0)
    n = 400
    pos = rng.uniform(-0.03, 0.03, (n, 3))
    group = rng.integers(0, 2, n)
    nl = VerletList(0.006, 0.0012, 0.2)
    vel = rng.normal(0, 1.0, (n, 3))
    for step in range(300):
        pos = pos + 2e-5 * vel
        cand = nl.update(pos, group)
        touching = brute_force_pairs(pos, group, 0.006)
        cand_set = {tuple(p) for p in cand}
        assert all(tuple(p) in cand_set for p in touching)
    assert 1 < nl.builds < 300


def test_no_pairs_across_groups():
    pos = np.zeros((4, 3))
    pairs = VerletList(0.006, 0.001, 0.2).build(pos, np.array([0, 1, 0, 1]))
    assert pairs.tolist() == [[0, 2], [1, 3]]
