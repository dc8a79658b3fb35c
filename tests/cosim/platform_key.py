"""The numerical platform a recording was made on, and how a run is compared with it.

The plant's compiled kernel multiplies small matrices with numpy's ``@`` and solves Wahba's problem
with ``np.linalg.svd``; numba compiles both into calls to scipy's OpenBLAS, and OpenBLAS picks its
kernels by CPU when it loads (``OPENBLAS_CORETYPE`` overrides the choice). Kernels for different CPUs
sum in different orders, so the last bits of the plant's sensor samples, and through them every
estimate, depend on the CPU and on the library versions: a 3 s study with ``OPENBLAS_CORETYPE=Nehalem``
differs from the same run with the Haswell kernels in 103 of its 140 columns, at 1e-18 to 1e-14.

A recording is therefore compared bit for bit on the platform it was recorded on (the same OpenBLAS
kernel set and the same numpy, scipy, numba and llvmlite), and elsewhere to :data:`CROSS_PLATFORM_ATOL`:
over a 100 s study the differences grew to 7.7e-12 between an AVX-512 machine's recording and this
Haswell-kernel one, and to 1.4e-11 between the Haswell and the Nehalem kernels on one machine
(quaternion components, rad/s, and the filters' sigmas in rad), while any change of an equation moves
the values by orders of magnitude more.
"""

from __future__ import annotations

import numpy as np

CROSS_PLATFORM_ATOL = 1e-9


def platform_key() -> dict[str, str]:
    """The OpenBLAS kernel set numba's kernels call, and the versions of the numerical packages."""
    import llvmlite
    import numba
    import scipy
    import scipy.linalg  # noqa: F401  (loads scipy's OpenBLAS, the one numba calls)
    from threadpoolctl import threadpool_info

    core = next((f"{i.get('version')}/{i.get('architecture')}" for i in threadpool_info()
                 if i.get("internal_api") == "openblas" and "scipy.libs" in i.get("filepath", "")), "unknown")
    return {"openblas": core, "numpy": np.__version__, "scipy": scipy.__version__, "numba": numba.__version__,
            "llvmlite": llvmlite.__version__}


def compare(ref: dict[str, np.ndarray], got: dict[str, np.ndarray], recorded_on: dict[str, str]) -> str | None:
    """None when ``got`` matches ``ref`` as the platform allows (bits on the recording's platform,
    :data:`CROSS_PLATFORM_ATOL` elsewhere), else a message naming the columns and the largest difference."""
    same = recorded_on == platform_key()
    differ, worst = [], 0.0
    for c, r in ref.items():
        r, g = np.asarray(r), np.asarray(got[c])
        if r.shape != g.shape:
            differ.append(c)
            worst = np.inf
            continue
        if np.array_equal(r, g):
            continue
        d = float(np.max(np.abs(r - g)))
        if same or not d <= CROSS_PLATFORM_ATOL:
            differ.append(c)
            worst = max(worst, d)
    if not differ:
        return None
    how = "bit for bit (same platform)" if same else f"to {CROSS_PLATFORM_ATOL:g} (recorded on {recorded_on})"
    return f"{len(differ)} columns differ {how}, e.g. {differ[:3]}: max |diff| {worst:.3g}"


def largest_difference(ref: dict[str, np.ndarray], got: dict[str, np.ndarray]) -> float:
    return max((float(np.max(np.abs(np.asarray(r) - np.asarray(got[c])))) for c, r in ref.items()), default=0.0)
