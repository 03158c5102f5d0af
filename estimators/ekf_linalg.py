"""Dense linear algebra of the EKF family: a symmetric rank-2k update of one triangle of a
sub-block of a larger buffer (BLAS dsyr2k), and symmetrising from that triangle.

scipy.linalg.blas wrappers cannot take a leading dimension (they would copy the sub-block), so
the Fortran routine is called through the function pointer scipy exports for Cython.
"""

from __future__ import annotations

import ctypes
from functools import lru_cache
from typing import Any

import numpy as np

from slamcmp.datasets.types import FloatArray


@lru_cache(maxsize=1)
def _dsyr2k() -> Any:
    try:
        from scipy.linalg import cython_blas

        capsule = cython_blas.__pyx_capi__["dsyr2k"]
        get_name = ctypes.pythonapi.PyCapsule_GetName
        get_name.restype = ctypes.c_char_p
        get_name.argtypes = [ctypes.py_object]
        get_pointer = ctypes.pythonapi.PyCapsule_GetPointer
        get_pointer.restype = ctypes.c_void_p
        get_pointer.argtypes = [ctypes.py_object, ctypes.c_char_p]
        address = get_pointer(capsule, get_name(capsule))
        d, i, c = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int), ctypes.c_char_p
        proto = ctypes.CFUNCTYPE(None, c, c, i, i, d, d, i, d, i, d, d, i)
        return proto(address)
    except Exception:  # pragma: no cover - BLAS without the Cython export: numpy fallback
        return None


def sym_rank_update(P: FloatArray, n: int, A: FloatArray, B: FloatArray) -> None:
    """In place: lower triangle of P[:n, :n] += A B^T + B A^T, with A, B of shape (n, k).

    P is a C-ordered square buffer (any size >= n); entries above the diagonal are left as they
    were. One dsyr2k call (O(n^2 k)), no temporary of size n^2.
    """
    f = _dsyr2k()
    if f is None or not P.flags.c_contiguous or P.dtype != np.float64:
        P[:n, :n] += A @ B.T + B @ A.T
        return
    Af = np.asfortranarray(A, dtype=np.float64)
    Bf = np.asfortranarray(B, dtype=np.float64)
    d = ctypes.POINTER(ctypes.c_double)
    one = ctypes.c_double(1.0)
    nn, kk, ld = ctypes.c_int(n), ctypes.c_int(Af.shape[1]), ctypes.c_int(P.shape[1])
    # Fortran sees the row-major buffer as P^T (column-major, leading dimension = row length):
    # its upper triangle is our lower one.
    f(b"U", b"N", ctypes.byref(nn), ctypes.byref(kk), ctypes.byref(one),
      Af.ctypes.data_as(d), ctypes.byref(nn), Bf.ctypes.data_as(d), ctypes.byref(nn),
      ctypes.byref(one), P.ctypes.data_as(d), ctypes.byref(ld))


@lru_cache(maxsize=8)
def _upper(w: int) -> tuple[Any, Any]:
    return np.triu_indices(w, 1)


def symmetric_from_lower(D: FloatArray) -> FloatArray:
    """The symmetric matrix whose lower triangle is that of D (a new array)."""
    out = np.array(D, dtype=np.float64)
    i, j = _upper(out.shape[0])
    out[i, j] = out[j, i]
    return out
