"""Shared pieces of every FMU: attitude maths (`attitude`), the numba helper (`jit`) and the
FMI adapter base classes (`fmu_adapter`, the only module here that imports pythonfmu)."""
