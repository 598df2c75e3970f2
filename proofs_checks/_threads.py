"""Run the checks with single-threaded OpenBLAS.

The checks do many small dense solves (``S ≲ 200``). On a small, shared machine
multi-threaded OpenBLAS spends most of that time spinning (a 152×152 ``solve`` measured
0.3 s instead of 1 ms under load), so :func:`single_threaded_blas` sets the thread count of
every OpenBLAS that numpy and scipy have loaded to 1 for the duration, and restores it.
It is best effort: if no OpenBLAS is found (another BLAS, another platform) it does
nothing. Setting ``OPENBLAS_NUM_THREADS=1`` before Python starts has the same effect.
"""

from __future__ import annotations

import contextlib
import ctypes
import glob
import os
from collections.abc import Iterator

_SET = (
    "scipy_openblas_set_num_threads64_",
    "scipy_openblas_set_num_threads",
    "openblas_set_num_threads64_",
    "openblas_set_num_threads",
)
_GET = (
    "scipy_openblas_get_num_threads64_",
    "scipy_openblas_get_num_threads",
    "openblas_get_num_threads64_",
    "openblas_get_num_threads",
)


def _libraries() -> list[tuple[ctypes.CDLL, str, str]]:
    import numpy
    import scipy

    out = []
    for pkg in (numpy, scipy):
        libs = os.path.join(os.path.dirname(os.path.dirname(pkg.__file__)), f"{pkg.__name__}.libs")
        for path in glob.glob(os.path.join(libs, "*openblas*.so*")):
            try:
                lib = ctypes.CDLL(path)
            except OSError:
                continue
            set_ = next((s for s in _SET if hasattr(lib, s)), None)
            get_ = next((g for g in _GET if hasattr(lib, g)), None)
            if set_ and get_:
                out.append((lib, set_, get_))
    return out


@contextlib.contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Within the block every loaded OpenBLAS runs on one thread (best effort)."""
    saved = []
    try:
        for lib, set_, get_ in _libraries():
            n = int(getattr(lib, get_)())
            getattr(lib, set_)(1)
            saved.append((lib, set_, n))
    except Exception:  # never let a performance tweak break a check
        pass
    try:
        yield
    finally:
        for lib, set_, n in saved:
            with contextlib.suppress(Exception):
                getattr(lib, set_)(n)
