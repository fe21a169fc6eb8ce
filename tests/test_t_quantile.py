"""model.cg's Student t quantile (pure Python, so that no station command pays scipy.stats' import) against
scipy.stats, which the tests may import."""

from __future__ import annotations

import pytest
from scipy import stats

from model.cg import t_quantile


@pytest.mark.parametrize("p", [0.975, 0.995])
def test_t_quantile_matches_scipy(p: float) -> None:
    for dof in [*range(1, 120), 250, 499, 500, 999, 1000, 1001, 2152, 4396, 20_000, 1_000_000]:
        ref = float(stats.t.ppf(p, dof))
        assert abs(t_quantile(p, dof) - ref) <= 1e-11 * ref, dof
