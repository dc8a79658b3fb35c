"""Numerical core of the CubeSat plant (no FMI imports).

- ``params``: every parameter with its unit and the paper's (or a stated CubeSat part's) default;
- ``orbit``: circular two-body orbit and the LVLH frame;
- ``environment``: Sun, eclipse, density, Earth rotation, IGRF-14 on a time grid;
- ``torques``: gravity gradient, SRP, drag, magnetic;
- ``dynamics``: Euler's equations with reaction wheels, quaternion kinematics, RK4;
- ``sensors``: LCT gyro (IAM-20380) and magnetometer (RM-3100), ADCS vector sensors;
- ``adcs``: Wahba SVD, Eq. 4 pointing law, B-dot and rate damping, wheel allocation, Eq. 16;
- ``kernel``: the one numba kernel per communication step;
- ``plant``: :class:`~plant_src.plant.CubeSatPlant`, the core class the FMU wraps;
- ``scenarios``: the paper's dynamic and nominal regimes as parameter values.
"""
