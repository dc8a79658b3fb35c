"""Run in a child process by ``test_sequential_load.py``: load the given FMUs side by side in this
process (each from its own new folder), step them interleaved, free them and delete their folders;
then do it all again from new folders. Prints one JSON line: per round, the outputs of every FMU
and the folder the shared package ``lct_common`` was imported from."""

from __future__ import annotations

import json
import shutil
import sys

from orchestrator.fmu_check import SEQ_STEPS, _Harness


def one_round(paths, n):
    hxs = [_Harness(p) for p in paths]
    insts = [hx.new() for hx in hxs]
    try:
        for inst in insts:
            inst.init()
        lct = sys.modules["lct_common"].__file__
        gens = [hx.steps(inst, 0) for hx, inst in zip(hxs, insts)]
        rows = [[] for _ in paths]
        for _ in range(n):
            for k, g in enumerate(gens):
                rows[k].append(next(g))
    finally:
        for inst in insts:
            inst.free()
        for hx in hxs:
            shutil.rmtree(hx.unzipdir, ignore_errors=True)
    return {"rows": rows, "lct_common": lct, "folders": [str(hx.unzipdir) for hx in hxs]}


if __name__ == "__main__":
    paths = sys.argv[1:]
    print(json.dumps([one_round(paths, SEQ_STEPS), one_round(paths, SEQ_STEPS)]))
