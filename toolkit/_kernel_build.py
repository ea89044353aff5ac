"""Ahead-of-time build of the simulator kernel (numba.pycc) into the extension `tcal.toolkit._kernel_aot`.

`setup.py` calls `extension()` at install time, so the first `tcal replay` after installing needs no JIT
compile (that cost ~5 s CPU sequential, ~14 s with `parallel=True`). The extension also exports
`source_hash()`: a hash of the kernel's sources at build time. `tcal.toolkit.simulate` uses the extension only
while that hash equals the one of the sources next to it (an edited kernel falls back to the numba JIT, which
says "compiling … (first run only)" while it compiles), so a stale build can never run.

    python -m tcal.toolkit._kernel_build OUTPUT_DIR     # build by hand (what setup.py does)
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
#: every file whose code ends up in the compiled kernel
SOURCES = ("_kernel.py", "vehicle.py", "tire.py", "control.py", "simulate_layout.py")
#: the kernel's argument types: simulate() passes every array fresh, writeable and C-contiguous
SIGNATURE = ("f8[:,:,::1](f8[:,::1], f8[:,::1], f8[:,:,::1], f8[:,::1], f8[:,::1], f8[:,::1], f8[:,::1], "
             "f8[:,::1], f8[:,:,::1], i8, i8, f8, i8, f8, f8, f8, f8[::1], f8[:,:,::1])")


def source_hash(folder: Path = HERE) -> int:
    """63-bit hash of the kernel sources (and the signature) in `folder`."""
    h = hashlib.sha256(SIGNATURE.encode())
    for name in SOURCES:
        h.update(name.encode() + b"\0" + (folder / name).read_bytes())
    return int.from_bytes(h.digest()[:8], "little") >> 1


def make_cc(output_dir: str | None = None) -> Any:
    """The numba.pycc `CC` exporting `kernel` (SIGNATURE) and `source_hash()` (i8)."""
    from numba.pycc import CC

    from . import _kernel

    cc = CC("_kernel_aot")
    if output_dir is not None:
        cc.output_dir = output_dir
    cc.verbose = False
    cc.export("kernel", SIGNATURE)(_kernel.kernel.py_func)  # prange compiles as range here
    ns: dict[str, Any] = {}
    exec(f"def source_hash():\n    return {source_hash()}", ns)  # the build-time hash as a constant
    cc.export("source_hash", "i8()")(ns["source_hash"])
    return cc


def extension() -> Any:
    """A setuptools Extension building `tcal.toolkit._kernel_aot` (see setup.py)."""
    return make_cc().distutils_extension()


if __name__ == "__main__":  # pragma: no cover
    import sys

    make_cc(sys.argv[1] if len(sys.argv) > 1 else str(HERE)).compile()


# --- loading at run time ------------------------------------------------------------------------------------

_notice: Any = None  # callable(text) -> context manager, set by the CLI (a spinner on stderr)
_loaded: tuple[Any, str] | None = None
_loaded_par: Any = None


def set_compile_notice(factory: Any) -> None:
    """`factory(text)` gives a context manager shown while the JIT compiles the kernel (None: nothing)."""
    global _notice
    _notice = factory


def _jit_cached(kernel: Any) -> bool:
    """True if numba has a cache index for the kernel (then the first call loads it instead of compiling)."""
    try:
        return Path(kernel._cache._cache_file._index_path).is_file()
    except Exception:  # numba internals moved: assume a compile (the notice is only a message)
        return False


def _jit_with_notice(kernel: Any) -> Any:
    def run(*args: Any) -> Any:
        if not kernel.signatures and _notice is not None and not _jit_cached(kernel):
            with _notice("compiling the simulator kernel (first run only)"):
                return kernel(*args)
        return kernel(*args)

    run.kind = "jit"  # type: ignore[attr-defined]
    return run


def load_kernel() -> tuple[Any, str]:
    """(kernel callable, "aot" | "jit"): the AOT extension while its build hash equals the sources' hash, else
    the numba JIT kernel (cached on disk by numba after its first compile). `TCAL_NO_AOT=1` forces the JIT."""
    global _loaded
    if _loaded is None:
        import os

        kernel = None
        if os.environ.get("TCAL_NO_AOT", "") in ("", "0"):
            try:
                import importlib

                aot = importlib.import_module(f"{__package__}._kernel_aot")  # the extension built by setup.py
                if aot.source_hash() == source_hash():
                    kernel = (aot.kernel, "aot")
            except ImportError:
                pass
        if kernel is None:
            from ._kernel import kernel as jit

            kernel = (_jit_with_notice(jit), "jit")
        _loaded = kernel
    return _loaded


def load_parallel_kernel() -> Any:
    """The numba JIT kernel parallel over scenarios (prange), for large batches; compiled on first use."""
    global _loaded_par
    if _loaded_par is None:
        from ._kernel import kernel_par

        _loaded_par = _jit_with_notice(kernel_par)
    return _loaded_par
