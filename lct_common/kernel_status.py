"""Return codes of the compiled FMU steps, shared by the estimator cores and the FMU adapter.

A compiled FMU step (``estimator_src.base``) returns 0 for a plain step, a positive code for a
step made with something to log, and a negative one for a refused step that changed nothing.
"""

FMU_BAD_INPUT = -1
"""Refused: an input or the step size failed the check (the adapter names which)."""
FMU_NONFINITE = -2
"""Refused: the step would have made an output (or the filter state) non-finite; the code is
``FMU_NONFINITE - k`` for the ``k``-th output slot (q_hat, omega_hat, then the diagnostics, in
their declaration order; past them: the filter state). The state was restored."""
FMU_REPAIRED = 1
"""Made a step, and a covariance repair is due to be logged."""
FMU_GATED = 2
"""Made a step without a sensor sample that lay outside the sensor's physical range."""
