"""numba's ``njit``, with numba's first dispatch spared the import of all of ``scipy.linalg``.

At the first call of any compiled function, cached or not, numba installs its lowering
registries, and ``numba.np.arraymath`` checks that BLAS is there by importing
``scipy.linalg.cython_blas``. Python imports the package first: ``scipy.linalg``'s
``__init__`` (its array-API layer clones numpy, importing ``numpy.f2py``, ``numpy.testing``
and ``numpy.ma``) took 0.34 s of the 1.8 s ``rip-dash simulate`` took
(``python -X importtime``), for a check the cached kernel does not need. :func:`preload_cython_blas`
loads that one extension module (20 ms; it imports nothing) under its own name first, so
numba's ``import scipy.linalg.cython_blas`` finds it in ``sys.modules`` and the package is
not loaded until something uses it (numba's LAPACK, compiling linear algebra, imports it
then as usual, and finds this same ``cython_blas``).

The modules that compile with numba take ``njit`` from here so the preload runs before any
dispatch. This module imports nothing from rip_dash.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import sys
from pathlib import Path

__all__ = ["njit", "preload_cython_blas"]

BLAS_MODULE = "scipy.linalg.cython_blas"


def preload_cython_blas() -> bool:
    """Load ``scipy.linalg.cython_blas`` without ``scipy.linalg``, once per process.

    Does nothing when it or ``scipy.linalg`` is already loaded, or scipy or the extension
    cannot be found (numba then imports it its own way).

    Returns
    -------
    bool
        Whether ``scipy.linalg.cython_blas`` is in ``sys.modules`` afterwards.
    """
    if BLAS_MODULE in sys.modules or "scipy.linalg" in sys.modules:
        return BLAS_MODULE in sys.modules
    try:
        spec = importlib.util.find_spec("scipy")  # scipy itself: numba imports it anyway
        if spec is None or not spec.submodule_search_locations:
            return False
        linalg = Path(next(iter(spec.submodule_search_locations))) / "linalg"
        for suffix in importlib.machinery.EXTENSION_SUFFIXES:
            path = linalg / f"cython_blas{suffix}"
            if path.is_file():
                break
        else:
            return False
        loader = importlib.machinery.ExtensionFileLoader(BLAS_MODULE, str(path))
        blas_spec = importlib.util.spec_from_file_location(BLAS_MODULE, path, loader=loader)
        if blas_spec is None:
            return False
        module = importlib.util.module_from_spec(blas_spec)
        sys.modules[BLAS_MODULE] = module
        try:
            loader.exec_module(module)
        except BaseException:
            del sys.modules[BLAS_MODULE]
            raise
    except (ImportError, OSError):
        return False
    return True


preload_cython_blas()

from numba import njit  # noqa: E402  (after the preload, which must precede any dispatch)
