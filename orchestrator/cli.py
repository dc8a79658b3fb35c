"""The ``lctsim`` command: build and check the FMUs, run co-simulations and the paper's study.

Subcommands are registered in :data:`COMMANDS`; each has a ``configure(parser)`` and a
``run(args) -> int``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _configure_build(p):
    p.add_argument("--force", action="store_true", help="rebuild even when nothing changed")
    p.add_argument("--only", nargs="+", metavar="MODEL_ID", help="build only these model identifiers")


def _run_build(args) -> int:
    from orchestrator import ssp_pack
    from orchestrator.build import FMU_DIR, build_all

    build_all(force=args.force, only=args.only)
    if not args.only:  # the .ssp archives carry every FMU
        ssp_pack.pack_all(FMU_DIR)
    return 0


def _configure_check(p):
    p.add_argument("paths", nargs="*", type=Path,
                   help="FMU files to check (default: every .fmu in fmus/ and fmus/native/, built first if needed)")
    p.add_argument("--timeout", type=float, default=300.0, help="seconds allowed per FMU (default 300)")


def _run_check(args) -> int:
    from orchestrator.build import FMU_DIR, build_all
    from orchestrator.fmu_check import check_isolated

    paths = args.paths
    if not paths:
        build_all(echo=lambda *_: None)
        paths = sorted(FMU_DIR.glob("*.fmu")) + sorted((FMU_DIR / "native").glob("*.fmu"))
    missing = [p for p in paths if not p.is_file()]
    if missing:
        print(f"error: no such FMU file: {', '.join(map(str, missing))}", file=sys.stderr)
        return 2
    failed = 0
    for path in paths:
        report = check_isolated(path, timeout_s=args.timeout)
        print(report.format(), flush=True)
        failed += not report.passed
    print(f"{len(paths) - failed} of {len(paths)} FMUs passed every check")
    return 1 if failed else 0


def _configure_runtime(p):
    from orchestrator import runtime

    runtime.configure(p)


def _run_runtime(args) -> int:
    from orchestrator import runtime

    return runtime.run(args)


COMMANDS = {
    "build": ("build every FMU of the project and pack the .ssp archives into fmus/", _configure_build, _run_build),
    "check": ("check FMUs in isolation (validation, lifecycle, independence, reset, bad input)",
              _configure_check, _run_check),
    "runtime": ("prepare a folder with what tools outside Python need to run the FMUs; print the lines to set",
                _configure_runtime, _run_runtime),
}


def _register_optional():
    """Subcommands of modules that may add themselves (co-simulation, study, benchmarks)."""
    try:
        from orchestrator import commands
    except ImportError:
        return
    COMMANDS.update(commands.COMMANDS)


class _Parser(argparse.ArgumentParser):
    """A bad option is one ``error:`` line (``--help`` shows the usage)."""

    def error(self, message):
        self.exit(2, f"error: {self.prog}: {message}\n")


def main(argv=None) -> int:
    _register_optional()
    ap = _Parser(prog="lctsim", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)
    for name, (help_, configure, _) in COMMANDS.items():
        configure(sub.add_parser(name, help=help_, description=help_))
    args = ap.parse_args(argv)
    from orchestrator.cosim.ssp_loader import SspError

    try:
        return COMMANDS[args.command][2](args)
    except SspError as err:   # a bad system or option: one line, no traceback
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
