"""``lctsim campaign CAMPAIGN.toml``, for ``orchestrator.commands``."""

from __future__ import annotations

import sys
import time
from pathlib import Path


def configure(p):
    p.add_argument("campaign", type=Path, help="a campaign file (TOML; see orchestrator/campaign/spec.py)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run on an existing Dask cluster (default: a LocalCluster on 127.0.0.1)")
    p.add_argument("--workers", type=int, default=None,
                   help="LocalCluster worker processes, one thread each (default: one per core)")
    p.add_argument("--out", type=Path, default=None, help="results folder (default: the campaign file's 'output')")
    p.add_argument("--no-build", action="store_true", help="use the FMUs in fmus/ as they are")
    p.add_argument("--no-report", action="store_true", help="only the table, no statistics or figures")


def run(args) -> int:
    from orchestrator.campaign import engine, spec, stats

    t0 = time.perf_counter()
    if args.workers is not None and args.workers < 1:
        raise SystemExit(f"error: --workers must be at least 1, got {args.workers}")
    if args.scheduler is not None and not args.scheduler.startswith(("tcp://", "tls://", "inproc://")):
        raise SystemExit(f"error: --scheduler {args.scheduler!r}: expected tcp://HOST:PORT")
    try:
        c = spec.load(args.campaign, args.out)
        if not args.no_build and _in_project(c.system):
            from orchestrator import commands

            commands._prepare(args)
        client, cluster = engine.start_client(args.scheduler, args.workers)
    except spec.CampaignError as err:
        raise SystemExit(f"error: {err}") from None
    try:
        res = engine.execute(c, client, echo=lambda s: print(s, file=sys.stderr))
    except spec.CampaignError as err:
        raise SystemExit(f"error: {err}") from None
    except KeyboardInterrupt:
        print(f"interrupted: the finished runs are kept in {c.out / 'rows'}; run the same command again to "
              "run the others", file=sys.stderr)
        return 130
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    print(f"{res['ok']} runs ok, {res['failed']} failed, {res['skipped']} done before; table {res['table']}")
    if not args.no_report:
        print(f"report: {stats.write_report(c)}")
    print(f"({time.perf_counter() - t0:.1f} s)")
    return 1 if res["failed"] else 0


def _in_project(system: Path) -> bool:
    from orchestrator.build import FMU_DIR

    try:
        system.resolve().relative_to(Path(FMU_DIR).resolve())
        return True
    except ValueError:
        return False
