"""benchmarks/inner_iterations.py: the trace of PO²PE's inner iterations (docs/chapter5.md, claim 7)."""

import numpy as np
import pytest

from benchmarks import inner_iterations


@pytest.mark.parametrize("capacity,inner", [(1, 2), (2, 2), (3, 2), (2, 3)])
def test_trace_starts_at_a_whole_outer_iteration_and_has_them_all(capacity, inner):
    rows = inner_iterations.trace(n=2, inner=inner, capacity=capacity, outer=3, seed=0)
    assert [row["j"] for row in rows] == list(range(1, inner + 1)) * 3
    # the first inner iteration starts at the target; each outer iteration has one progress figure, at its end
    assert all(row["dist"] == 0.0 for row in rows if row["j"] == 1) or capacity > 1
    assert [np.isfinite(row["progress"]) for row in rows] == [row["j"] == inner for row in rows]


def test_second_inner_step_goes_back_by_the_equations():
    # n = 11, J = 2, C = 1 (Table B.8 with J = 2): the second step points back along the first (claim 7)
    rows = inner_iterations.trace(n=11, inner=2, capacity=1, outer=8, seed=0)
    cosines = [row["cos_first"] for row in rows if row["j"] == 2 and np.isfinite(row["cos_first"])]
    assert len(cosines) >= 6 and np.median(cosines) < -0.9
    # and most outer iterations end with the new target behind the old one
    progress = [row["progress"] for row in rows if np.isfinite(row["progress"])]
    assert sum(p < 0 for p in progress) > len(progress) / 2
    assert "take a step" in inner_iterations.summary(rows)
