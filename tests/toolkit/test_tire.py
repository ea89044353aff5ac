"""Magic Formula (eqs. 10–11): exact κ*, symmetry, and the paper's fig. 4 reconstruction."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tcal.toolkit.tire import HIGH_MU, LOW_MU, kappa_peak, mf_dmu_dkappa, mf_mu, mu_peak


@settings(max_examples=60, deadline=None)
@given(st.floats(2.0, 20.0), st.floats(1.05, 1.9), st.floats(0.2, 1.2), st.floats(-3.0, 0.95))
def test_kappa_peak_against_dense_search(B, C, D, E):
    k_star = kappa_peak(B, C, E)
    grid = np.linspace(0, 3 * k_star, 600001)
    mu = mf_mu(grid, B, C, D, E)
    k_grid = grid[np.argmax(mu)]
    assert k_star == pytest.approx(k_grid, abs=3 * (grid[1] - grid[0]))
    assert mf_mu(k_star, B, C, D, E) == pytest.approx(D, rel=1e-12)
    assert mf_dmu_dkappa(k_star, B, C, D, E) == pytest.approx(0.0, abs=1e-9)


def test_no_interior_peak():
    assert np.isinf(kappa_peak(5.0, 0.9, 0.0))
    assert mu_peak(5.0, 0.9, 1.0, 0.0) == pytest.approx(np.sin(0.9 * np.pi / 2))


@given(st.floats(-1.5, 1.5))
def test_odd_symmetry(k):
    assert mf_mu(-k, 3.18, 1.5546, 0.62, -0.5) == pytest.approx(-mf_mu(k, 3.18, 1.5546, 0.62, -0.5), abs=1e-15)


def test_derivative_numeric():
    k = np.linspace(-1, 1, 41)
    h = 1e-6
    num = (mf_mu(k + h, 4.0, 1.6, 0.8, 0.3) - mf_mu(k - h, 4.0, 1.6, 0.8, 0.3)) / (2 * h)
    assert np.allclose(mf_dmu_dkappa(k, 4.0, 1.6, 0.8, 0.3), num, atol=1e-6)


def test_paper_surfaces():
    assert HIGH_MU.kappa_peak == pytest.approx(0.50, abs=0.005)
    assert LOW_MU.kappa_peak == pytest.approx(0.36, abs=0.005)
    # Spinning-wheel friction D sin(Cπ/2) relative to the peak: the paper's 14.1 / 21.9 kN.
    for s in (HIGH_MU, LOW_MU):
        assert s.mu(1e9) / s.mu_peak == pytest.approx(14.1 / 21.9, abs=0.002)
    # Peak force of the 3.6 t reference machine on high μ: the paper's 21.9 kN.
    assert HIGH_MU.mu_peak * 3600 * 9.81 == pytest.approx(21.9e3, rel=0.005)
