"""The paper's two scenarios as plant parameter values ("Simulating the Scenarios ...").

Both start at q0 = [0, 0, 0, 1] (body axes on the inertial axes, not on LVLH) and last 800 s.
The plant tests' copy of ``data/paper/scenarios.toml`` (whence the ``.ssv`` sets); test_ssp.py holds them equal.
"""

from __future__ import annotations

STOP_TIME = 800.0
"""Duration of both scenarios, s."""

SCENARIOS: dict[str, dict] = {
    "dynamic": {"q0": [0.0, 0.0, 0.0, 1.0], "omega0": [0.22, 0.24, 0.24], "control_mode": 2},
    "nominal": {"q0": [0.0, 0.0, 0.0, 1.0], "omega0": [0.01, 0.01, 0.01], "control_mode": 1},
}


def scenario(name: str) -> dict:
    """Plant parameter overrides of scenario ``name`` (a copy; keys are FMU parameter names)."""
    try:
        s = SCENARIOS[name]
    except KeyError:
        raise ValueError(f"unknown scenario {name!r}; known: {sorted(SCENARIOS)}") from None
    return {k: (list(v) if isinstance(v, list) else v) for k, v in s.items()}
