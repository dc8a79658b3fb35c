"""The FMUs load one after another and side by side in one process, in any order, each from a
folder its host deletes after the run (what ``fmpy.simulate_fmu`` does); FMUs of one build share
the interpreter's modules while their folders exist."""

import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from orchestrator.fmu_check import _run_sequence

HERE = Path(__file__).parent


def eulerian_circuit(n: int) -> list[int]:
    """A closed walk over the complete directed graph on ``n`` nodes with self-loops that uses every
    edge once (Hierholzer): ``n * n + 1`` visits, every ordered pair ``(a, b)`` consecutive once."""
    unused = {a: list(range(n)) for a in range(n)}
    stack, walk = [0], []
    while stack:
        a = stack[-1]
        if unused[a]:
            stack.append(unused[a].pop())
        else:
            walk.append(stack.pop())
    return walk[::-1]


def test_the_circuit_covers_every_ordered_pair_once():
    order = eulerian_circuit(6)
    pairs = list(zip(order[:-1], order[1:]))
    assert len(order) == 37
    assert sorted(pairs) == [(a, b) for a in range(6) for b in range(6)]


@pytest.fixture(scope="module")
def lone_runs(built_fmus):
    """Each FMU's outputs when it is the only FMU its process ever loads (the processes run side by side)."""
    with ThreadPoolExecutor(len(built_fmus)) as pool:
        runs = pool.map(lambda path: _run_sequence([path])[0], built_fmus.values())
        return dict(zip(built_fmus, runs))


@pytest.mark.fmu
def test_every_ordered_pair_of_fmus_loads_one_after_another(built_fmus, lone_runs):
    ids = sorted(built_fmus)
    order = eulerian_circuit(len(ids))
    runs = _run_sequence([built_fmus[ids[i]] for i in order], timeout_s=600)
    assert len(runs) == len(order)
    for k, i in enumerate(order):
        after = ids[order[k - 1]] if k else "nothing"
        assert runs[k] == lone_runs[ids[i]], f"load {k + 1}: {ids[i]} after {after} differs from its lone run"


@pytest.mark.fmu
def test_fmus_side_by_side_share_the_interpreter_and_reload_from_new_folders(built_fmus, lone_runs):
    ids = sorted(built_fmus)
    proc = subprocess.run([sys.executable, str(HERE / "side_by_side.py"), *map(str, (built_fmus[i] for i in ids))],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    rounds = json.loads(proc.stdout.strip().splitlines()[-1])
    for r in rounds:
        # one copy of the shared package for all six, from the first FMU's folder
        assert r["lct_common"].startswith(r["folders"][0] + "/"), r["lct_common"]
        for k, mid in enumerate(ids):
            assert r["rows"][k] == lone_runs[mid], f"{mid} side by side differs from its lone run"
    assert rounds[0]["folders"][0] != rounds[1]["folders"][0]


_SIMULATE = """
import json, sys
import fmpy
out = []
for path in sys.argv[1:]:
    r = fmpy.simulate_fmu(path, stop_time=0.5, output_interval=0.005)
    out.append([len(r), float(r[-1][1])])
print(json.dumps(out))
"""


@pytest.mark.fmu
def test_fmpy_simulate_fmu_of_one_fmu_after_another(built_fmus):
    # what a notebook does: fmpy.simulate_fmu extracts each FMU into a new folder and deletes it after
    order = ["EstimatorDiscretization", "EstimatorUsque", "CubeSatPlant", "EstimatorDiscretization"]
    proc = subprocess.run([sys.executable, "-c", _SIMULATE, *(str(built_fmus[m]) for m in order)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    runs = json.loads(proc.stdout.strip().splitlines()[-1])
    assert [n for n, _ in runs] == [101] * len(order)
    assert runs[0] == runs[-1]
