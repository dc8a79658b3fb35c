"""Shared fixtures: the FMUs of the project, built once per session (skipped when up to date)."""

import pytest


@pytest.fixture(scope="session")
def built_fmus():
    """Model identifier -> path of every FMU the build produces."""
    from orchestrator.build import build_one, discover

    return {src.model_identifier: build_one(src)[0] for src in discover()}
