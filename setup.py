"""Builds the simulator kernel ahead of time (tcal.toolkit._kernel_aot, numba.pycc) when numba and a C
compiler are there; otherwise, or if the build fails, tcal installs without it and JIT-compiles on first use.
Everything else is in pyproject.toml."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

from setuptools import setup
from setuptools.command.build_ext import build_ext


class OptionalAOTBuild(build_ext):
    """build_ext that prepares numba.pycc object files and never fails the install."""

    def build_extension(self, ext):  # noqa: ANN001
        try:
            if getattr(ext, "_cc", None) is not None:
                ext._prepare_object_files(self)
            super().build_extension(ext)
        except Exception as exc:  # a missing compiler must not stop the install
            warnings.warn(f"tcal: ahead-of-time kernel not built ({exc}); it will be JIT-compiled on first use",
                          stacklevel=1)


def _extensions() -> list:
    """The AOT kernel extension, or [] without numba. The kernel's modules import only numpy and numba, so
    they are loaded from the source tree under their package names without running any package __init__."""
    import importlib.util
    import types

    if importlib.util.find_spec("numba") is None:
        return []
    root = Path(__file__).resolve().parent
    try:
        for name, folder in (("tcal", None), ("tcal.toolkit", root / "toolkit")):
            if name not in sys.modules:
                mod = types.ModuleType(name)
                mod.__path__ = [str(folder)] if folder else []
                sys.modules[name] = mod
        from tcal.toolkit._kernel_build import extension

        return [extension()]
    except Exception as exc:
        warnings.warn(f"tcal: ahead-of-time kernel not built ({exc}); it will be JIT-compiled on first use",
                      stacklevel=1)
        return []


setup(ext_modules=_extensions(), cmdclass={"build_ext": OptionalAOTBuild})
