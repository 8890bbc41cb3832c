"""Properties of the graph code (Eq. 10, Sec. 4)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formation_core.errors import GraphError
from formation_core.graph import (
    gamma_matrix,
    has_spanning_tree,
    laplacian,
    laplacian_row,
    quadratic_roots,
    stability,
    validate_receive_from,
)

pytestmark = pytest.mark.unit
PAPER = {1: [2, 3], 2: [1, 4], 3: [1, 6], 4: [2, 5], 5: [4, 6], 6: [3, 5]}
IDS = [1, 2, 3, 4, 5, 6]


@st.composite
def digraphs(draw, max_n=8):
    n = draw(st.integers(2, max_n))
    ids = sorted(draw(st.sets(st.integers(1, 40), min_size=n, max_size=n)))
    rf = {i: sorted(draw(st.sets(st.sampled_from([j for j in ids if j != i]), max_size=n - 1))) for i in ids}
    return ids, rf


@given(digraphs())
def test_laplacian_rows_sum_to_zero_and_diagonal_is_in_degree(g):
    ids, rf = g
    lap = laplacian(rf, ids)
    assert np.allclose(lap.sum(axis=1), 0.0)
    assert np.array_equal(np.diag(lap), [len(rf[i]) for i in ids])
    for r, i in enumerate(ids):
        for c, j in enumerate(ids):
            if i != j:
                assert lap[r, c] == (-1.0 if j in rf[i] else 0.0)  # rows are receivers: l_ij = -g_ij


@given(digraphs())
def test_laplacian_row_is_the_agents_row_of_L(g):
    ids, rf = g
    lap = laplacian(rf, ids)
    for r, i in enumerate(ids):
        assert np.array_equal(laplacian_row(i, rf[i], ids), lap[r])


@given(digraphs())
def test_spanning_tree_iff_zero_is_a_simple_eigenvalue_of_L(g):
    # Known result for directed graphs: L has rank n-1 exactly when a directed spanning tree exists.
    ids, rf = g
    lap = laplacian(rf, ids)
    rank = np.linalg.matrix_rank(lap, tol=1e-9)
    assert has_spanning_tree(rf, ids) == (rank == len(ids) - 1)


@given(digraphs(), st.floats(0.05, 5), st.floats(0.05, 5), st.floats(0.0, 5))
@settings(max_examples=60)
def test_eig_gamma_are_the_roots_of_the_per_eigenvalue_quadratics(g, alpha, beta, gamma):
    # det(sI - Gamma) = prod_k [s^2 + (alpha + gamma mu_k) s + (beta + mu_k)] for the eigenvalues mu_k of L
    ids, rf = g
    lap = laplacian(rf, ids)
    eig = np.sort_complex(np.linalg.eigvals(gamma_matrix(lap, alpha, beta, gamma)))
    roots = np.sort_complex(np.concatenate([np.roots([1.0, alpha + gamma * mu, beta + mu])
                                            for mu in np.linalg.eigvals(lap)]))
    # Directed Laplacians can be defective (Jordan blocks of repeated eigenvalues), whose eigenvalues
    # numpy finds only to about eps**(1/k) for a block of size k: compare to 1e-3.
    assert np.allclose(np.sort(eig.real), np.sort(roots.real), atol=1e-3)
    rep = stability(rf, ids, alpha, beta, gamma)
    assert rep.stable == (rep.margin < 0)
    assert rep.margin == pytest.approx(max(roots.real), abs=1e-3)


def test_default_gains_are_stable_on_the_paper_graph_with_margin_minus_one():
    # alpha = beta + 1 and gamma = 1 factor each quadratic as (s + 1)(s + 1 + mu_k): margin -1.
    # the paper's L is diagonalisable, so the repeated eigenvalue -1 of Gamma (which eig(Gamma) finds
    # only to about 1e-8) comes out to the last digits from the per-eigenvalue quadratics
    rep = stability(PAPER, IDS, 2.0, 1.0, 1.0)
    assert rep.stable and rep.spanning_tree
    assert rep.margin == pytest.approx(-1.0, abs=1e-12)


def test_a_directed_cycle_with_tiny_damping_is_found_unstable():
    cycle = {i: [i % 6 + 1] for i in IDS}
    rep = stability(cycle, IDS, 0.01, 1.0, 0.01)
    assert not rep.stable and rep.margin > 0


@pytest.mark.parametrize("rf, match", [
    ({1: [1], 2: []}, "itself"),
    ({1: [7], 2: []}, "unknown UAV 7"),
    ({1: [2, 2], 2: []}, "twice"),
    ({9: [1], 1: [], 2: []}, "not one of the UAVs"),
])
def test_bad_graphs_are_rejected_with_the_offending_id(rf, match):
    with pytest.raises(GraphError, match=match):
        validate_receive_from(rf, [1, 2])


@given(digraphs(), st.floats(0.1, 5), st.floats(0.1, 5), st.floats(0, 5))
def test_a_stability_report_kept_for_a_graph_is_the_one_computed_afresh(g, alpha, beta, gamma):
    from formation_core import graph

    ids, rf = g
    first = stability(rf, ids, alpha, beta, gamma)
    again = stability({u: list(row) for u, row in rf.items()}, list(ids), alpha, beta, gamma)  # equal, not the same
    graph._STABILITY.clear()
    assert again == first == stability(rf, ids, alpha, beta, gamma)
    changed = {**rf, ids[0]: [j for j in ids if j != ids[0]]}
    assert stability(changed, ids, alpha, beta, gamma) == graph._stability(changed, ids, alpha, beta, gamma)


def test_a_graph_refused_is_refused_every_time_it_is_checked():
    for _ in range(2):
        with pytest.raises(GraphError, match="unknown UAV 7"):
            stability({1: [7], 2: []}, [1, 2], 1.0, 1.0, 1.0)


coefficients = st.complex_numbers(max_magnitude=50, allow_nan=False, allow_infinity=False).filter(
    lambda z: z == 0 or abs(z) > 1e-100)  # no subnormals: a complex division of them overflows


@given(coefficients, coefficients)
def test_quadratic_roots_sum_to_minus_b_and_multiply_to_c(b, c):
    r1, r2 = quadratic_roots(b, c)
    assert abs(r1 + r2 + b) <= 1e-9 * (1 + abs(b) + abs(c))
    assert abs(r1 * r2 - c) <= 1e-9 * (1 + abs(b) ** 2 + abs(c))


def test_a_double_root_comes_out_exact():
    assert quadratic_roots(2.0, 1.0) == (-1.0, -1.0)



def test_without_drops_the_gone_uavs_as_rows_and_from_rows():
    from formation_core.graph import remove_uav, without

    rows = {1: [3, 2], 2: [1], 3: [1, 2], 4: [3]}
    assert without(rows, {3}) == {1: [2], 2: [1], 4: []}
    assert without(rows, {3}) == {u: sorted(r) for u, r in remove_uav(rows, 3).items()}
    assert without(rows, ()) == {1: [2, 3], 2: [1], 3: [1, 2], 4: [3]}
