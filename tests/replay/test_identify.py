"""Push-phase detection, drive-curve and pile identification on constructed signals with known answers."""

import numpy as np
import pytest

from tcal.replay.identify import PushPhase, find_push, fit_drive_curve, fit_pile
from tcal.toolkit.errors import TcalError

T = np.arange(0, 60, 0.01)


def _pulse(t0, t1, level=15e3):
    return np.where((T >= t0) & (T <= t1), level, 0.0)


def test_single_push_bounds():
    ph = find_push(T, _pulse(2.0, 9.0))
    assert ph.t_start == pytest.approx(2.0, abs=0.011) and ph.t_end == pytest.approx(9.0, abs=0.011)
    assert ph.n_pushes == 1


def test_longest_of_several_pushes_and_gap_merging():
    fp = _pulse(1, 4) + _pulse(10, 20) + _pulse(20.3, 25) + _pulse(40, 43)
    ph = find_push(T, fp)
    assert ph.n_pushes == 3  # the 0.3 s dip inside 10–25 s is one push
    assert ph.t_start == pytest.approx(10.0, abs=0.011) and ph.t_end == pytest.approx(25.0, abs=0.011)


@pytest.mark.parametrize("fp", [np.zeros_like(T), _pulse(5, 5.5), _pulse(5, 30, level=1500.0)])
def test_no_push(fp):
    with pytest.raises(TcalError, match="no push phase"):
        find_push(T, fp)


def test_drive_curve_recovered_exactly():
    w = np.linspace(5, 38, 400)
    tq = 900.0 * (1 - w / 40.0)
    c = fit_drive_curve(w, tq)
    assert c.identified and c.stall_torque == pytest.approx(900.0) and c.free_speed == pytest.approx(40.0)
    flat = fit_drive_curve(w, np.full_like(w, 300.0) + np.random.default_rng(0).normal(0, 5, w.size))
    assert not flat.identified


def test_pile_recovered():
    t = np.arange(0, 5, 0.01)
    v = 1.0 * np.exp(-t / 0.3)
    x = 0.3 * (1 - np.exp(-t / 0.3))
    fp = 1e5 * x + 1e4 * v
    ph = PushPhase(0, len(t) - 1, 0.0, 5.0, 2000.0)
    p = fit_pile(t, v, fp, ph, (1.0, 1.0))
    assert p.identified and p.stiffness == pytest.approx(1e5, rel=1e-3) and p.damping == pytest.approx(1e4, rel=1e-2)


def test_every_push_in_time_order_and_the_one_near_a_window():
    from tcal.replay.identify import find_pushes

    fp = _pulse(1, 4) + _pulse(10, 20) + _pulse(20.3, 25) + _pulse(40, 43) + _pulse(50, 50.5)
    phases = find_pushes(T, fp)
    assert [(round(p.t_start, 1), round(p.t_end, 1)) for p in phases] == [(1.0, 4.0), (10.0, 25.0), (40.0, 43.0)]
    assert all(p.n_pushes == 3 for p in phases)  # the 0.5 s blip at 50 s is no push
    assert find_push(T, fp, near=(39.0, 44.0)).t_start == pytest.approx(40.0, abs=0.011)
    assert find_push(T, fp, near=(0.0, 3.0)).t_end == pytest.approx(4.0, abs=0.011)
