"""Numerical cores of the LCT attitude estimators (no FMI imports: see pyproject's import contract)."""
