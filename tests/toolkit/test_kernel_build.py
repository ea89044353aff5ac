"""The simulator kernel built ahead of time (numba.pycc) gives the JIT kernel's numbers bit for bit, is used
only while its build hash matches the sources, and the JIT path announces its first-run compile."""

from __future__ import annotations

import contextlib

import numpy as np
import pytest

from tcal.toolkit import _kernel_build as kb
from tcal.toolkit.control import ESParams, PIDParams
from tcal.toolkit.params import MachineParams
from tcal.toolkit.simulate import Controller, SimInputs, simulate, surfaces_array
from tcal.toolkit.tire import MagicFormula

try:
    import importlib

    _kernel_aot = importlib.import_module("tcal.toolkit._kernel_aot")
except ImportError:  # pragma: no cover - installed without a C compiler
    _kernel_aot = None


@pytest.fixture()
def fresh(monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setattr(kb, "_loaded", None)
    yield
    kb._loaded = None


@pytest.mark.skipif(_kernel_aot is None or _kernel_aot.source_hash() != kb.source_hash(),
                    reason="AOT kernel not built, or built from other sources (pip install -e . rebuilds it)")
def test_aot_equals_jit_bit_for_bit(fresh, monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(4)
    S = 5
    surf = np.stack([surfaces_array(MagicFormula(rng.uniform(2, 8), rng.uniform(1.2, 1.9), rng.uniform(0.3, 0.9),
                                                 rng.uniform(-0.5, 0.3))) for _ in range(S)])
    n = 3001
    inp = SimInputs(surfaces=surf, v0=rng.uniform(0.5, 1.5, S), pile_x=np.full(S, 0.8),
                    torque=np.tile(np.linspace(2e3, 8e3, n), (S, 1)), foot=np.zeros(n))
    ctl = Controller(True, 0.3, PIDParams(), ESParams())
    assert kb.load_kernel()[1] == "aot"
    a = simulate(MachineParams(), ctl, inp, 3.0)
    kb._loaded = None
    monkeypatch.setenv("TCAL_NO_AOT", "1")
    assert kb.load_kernel()[1] == "jit"
    b = simulate(MachineParams(), ctl, inp, 3.0)
    assert np.array_equal(a.rec, b.rec, equal_nan=True)
    assert np.isfinite(a.rec).all()


def test_stale_build_is_not_used(fresh, monkeypatch: pytest.MonkeyPatch) -> None:
    real = kb.source_hash()
    monkeypatch.setattr(kb, "source_hash", lambda folder=kb.HERE: real + 1)  # the sources changed since the build
    assert kb.load_kernel()[1] == "jit"


def test_source_hash_follows_every_kernel_source(tmp_path) -> None:
    for name in kb.SOURCES:
        (tmp_path / name).write_bytes((kb.HERE / name).read_bytes())
    h0 = kb.source_hash(tmp_path)
    assert h0 == kb.source_hash()
    for name in kb.SOURCES:
        p = tmp_path / name
        orig = p.read_bytes()
        p.write_bytes(orig + b"\n# edit\n")
        assert kb.source_hash(tmp_path) != h0, name
        p.write_bytes(orig)


def test_jit_compile_is_announced_once(monkeypatch: pytest.MonkeyPatch) -> None:
    shown: list[str] = []

    @contextlib.contextmanager
    def notice(text: str):
        shown.append(text)
        yield

    class FakeJit:
        signatures: list = []

        def __call__(self, *args):
            self.signatures.append(args)
            return sum(args)

    monkeypatch.setattr(kb, "_jit_cached", lambda k: False)
    kb.set_compile_notice(notice)
    try:
        run = kb._jit_with_notice(FakeJit())
        assert run(1, 2) == 3 and run(3, 4) == 7
    finally:
        kb.set_compile_notice(None)
    assert shown == ["compiling the simulator kernel (first run only)"]


def test_large_batches_run_parallel_with_the_same_numbers(fresh) -> None:
    """From PARALLEL_MIN_BATCH scenarios the prange kernel runs; each scenario equals its sequential run."""
    from tcal.toolkit import simulate as sim

    S = sim.PARALLEL_MIN_BATCH
    rng = np.random.default_rng(7)
    surf = np.stack([surfaces_array(MagicFormula(rng.uniform(2, 8), 1.55, rng.uniform(0.3, 0.9), 0.0))
                     for _ in range(S)])
    inp = SimInputs(surfaces=surf, v0=np.ones(S), pile_x=np.full(S, 0.8))
    ctl = Controller(True, 0.4, PIDParams(), ESParams())
    assert sim._kernel(S) is kb.load_parallel_kernel() and sim._kernel(S - 1) is kb.load_kernel()[0]
    big = simulate(MachineParams(), ctl, inp, 2.0)
    few = simulate(MachineParams(), ctl, SimInputs(surfaces=surf[:3], v0=np.ones(3), pile_x=np.full(3, 0.8)), 2.0)
    assert np.array_equal(big.rec[:3], few.rec, equal_nan=True)


def test_jit_cache_entries_are_keyed_by_every_kernel_source() -> None:
    """numba's disk cache checks only _kernel.py's time stamp; the JIT kernels carry the hash of all the sources
    they inline in their names (so their cache files), so an edit to vehicle.py alone cannot load a stale one."""
    from tcal.toolkit import _kernel

    tag = f"{kb.source_hash():016x}"[:12]
    assert _kernel.kernel.py_func.__name__ == f"kernel_{tag}"
    assert _kernel.kernel_par.py_func.__qualname__ == f"kernel_par_{tag}"
