"""Shared fixtures: the FMUs of the project, built once per session (skipped when up to date)."""

import pytest


@pytest.fixture(scope="session")
def built_fmus():
    """Model identifier -> path of every FMU the build produces."""
    from orchestrator.build import build_one, discover

    return {src.model_identifier: build_one(src)[0] for src in discover()}


@pytest.fixture(scope="session")
def built_native_fmus(built_fmus):
    """Model identifier -> path of every native (C) estimator FMU, built from its Python twin."""
    from orchestrator.native import build_native_all

    return {p.stem: p for p in build_native_all(echo=lambda *a: None)}


# pythonfmu 0.7.0 tears down its embedded-Python helper thread from a C destructor when the
# process exits; in a Python host that already finalised its interpreter this sometimes aborts
# ("corrupted double-linked list", SIGABRT) after everything has run (PythonFMU issues/213 and /228 on GitHub).
# The test process loads FMUs in-process, so once pytest has reported, leave without running
# the C destructors and keep pytest's own exit status.
def pytest_sessionfinish(session, exitstatus):
    session.config._lct_exitstatus = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    import os
    import sys

    status = getattr(config, "_lct_exitstatus", None)
    if status is not None and os.environ.get("LCT_HARD_EXIT", "1") == "1":
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)
