"""Numerical core of the CubeSat plant (no FMI imports).

- ``params``: every parameter with its unit and the paper's (or a stated CubeSat part's) default;
- ``orbit``: frames and orbit: circular two-body orbit, the LVLH frame, frame changes;
- ``environment``: Sun, eclipse, density, Earth rotation, IGRF-14 on a time grid;
- ``torques``: gravity gradient, SRP, drag, magnetic;
- ``dynamics``: Euler's equations with reaction wheels, quaternion kinematics, RK4;
- ``sensors``: LCT gyro (IAM-20380) and magnetometer (RM-3100), ADCS vector sensors;
- ``adcs``: Wahba SVD, Eq. 4 pointing law, B-dot and rate damping, wheel allocation, Eq. 16, one ADCS cycle;
- ``state``: the kernel's named records (constants, state, outputs), each laid out once;
- ``kernel``: the step kernel, which schedules the modules above on the tick grid;
- ``plant``: :class:`~plant_src.plant.CubeSatPlant`, the core class the FMU wraps.

Each equation has one home, a numba-compiled function of its physics module, which the kernel calls and
the tests exercise. The paper's two scenarios are data: ``data/paper/scenarios.toml``.
"""
