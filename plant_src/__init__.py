"""Numerical core of the CubeSat plant (no FMI imports)."""
