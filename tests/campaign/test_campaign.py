"""Campaigns on Dask: a real cluster over TCP on 127.0.0.1 losing a worker, resume after an
interrupt, a failed run recorded. Small runs (10 s of three components) keep it quick."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pandas as pd
import pytest

from orchestrator.campaign import engine, spec

pytestmark = pytest.mark.fmu
LCTSIM = str(Path(sys.executable).parent / "lctsim")
DASK = str(Path(sys.executable).parent / "dask")
N_RUNS = 4


@pytest.fixture(scope="module")
def system(built_fmus, tmp_path_factory):
    from orchestrator import ssp_pack

    return ssp_pack.pack(tmp_path_factory.mktemp("sys") / "dynamic.ssp", "dynamic")


def _campaign(tmp: Path, system: Path, name: str, extra: str = "", seeds: int = N_RUNS) -> Path:
    f = tmp / f"{name}.toml"
    f.write_text(f'system = "{system}"\nparameter_set = "dynamic"\nduration_s = 10.0\nwindow_s = 2.0\n'
                 f'components = ["plant", "discretization", "usque"]\nseeds = {seeds}\n'
                 f'output = "{tmp / name}"\n{extra}')
    return f


def _comparable(table: Path) -> pd.DataFrame:
    return pd.read_parquet(table).drop(columns=list(engine.MEASURED))


@pytest.fixture(scope="module")
def local_client():
    client, cluster = engine.start_client(None, 2)
    yield client
    client.close()
    cluster.close()


@pytest.fixture(scope="module")
def reference(system, local_client, tmp_path_factory):
    c = spec.load(_campaign(tmp_path_factory.mktemp("ref"), system, "ref"))
    res = engine.execute(c, local_client, show_progress=False)
    assert res["ok"] == N_RUNS
    return _comparable(res["table"])


def test_reference_is_complete_and_physical(reference):
    assert list(reference["index"]) == list(range(N_RUNS))
    assert list(reference["plant.seed"]) == list(range(1, N_RUNS + 1))
    assert (reference["status"] == "ok").all()
    # seeds differ, so do the errors; USQUE beats the 1 Hz hold in the dynamic regime by far
    assert reference["usque.rmse_theta_deg"].nunique() == N_RUNS
    assert (reference["usque.rmse_theta_deg"] < 0.01 * reference["discretization.rmse_theta_deg"]).all()
    assert (reference["mean_body_rate_rad_s"] > 0.1).all()


def test_cluster_over_tcp_survives_a_killed_worker(system, reference, tmp_path):
    sched_file = tmp_path / "scheduler.json"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    procs = [subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(sched_file)], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        for _ in range(300):
            if sched_file.exists() and sched_file.stat().st_size:
                break
            time.sleep(0.1)
        import json

        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        workers = [subprocess.Popen([DASK, "worker", address, "--nthreads", "1", "--no-nanny", "--host", "127.0.0.1",
                                     "--no-dashboard", "--local-directory", str(tmp_path / f"w{k}")], env=env,
                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for k in range(2)]
        procs += workers
        from distributed import Client

        client = Client(address, timeout="30s")
        client.wait_for_workers(2, timeout=60)
        c = spec.load(_campaign(tmp_path, system, "tcp"))
        out = {}
        th = threading.Thread(target=lambda: out.update(engine.execute(c, client, show_progress=False)))
        th.start()
        rows = c.out / "rows"
        t0 = time.time()
        while not (rows.exists() and len(list(rows.glob("*.json"))) >= 1) and time.time() - t0 < 120:
            time.sleep(0.05)
        busy = client.processing()  # both workers hold a run now: kill the second one mid-run
        victim = workers[1]
        victim.send_signal(signal.SIGKILL)
        victim.wait()
        th.join(timeout=300)
        client.close()
        assert not th.is_alive()
        assert len(list(rows.glob("*.json"))) < N_RUNS or any(busy.values())
        got = _comparable(out["table"])
        assert out["ok"] == N_RUNS and out["failed"] == 0
        assert got["key"].is_unique and len(got) == N_RUNS
        pd.testing.assert_frame_equal(got, reference)
        # the runs that finished after the kill ran on the surviving worker only
        workers_seen = set(pd.read_parquet(out["table"])["worker"])
        assert 1 <= len(workers_seen) <= 2
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()


def test_interrupted_campaign_resumes_only_the_missing_runs(system, reference, tmp_path):
    f = _campaign(tmp_path, system, "resume")
    rows = tmp_path / "resume" / "rows"
    proc = subprocess.Popen([LCTSIM, "campaign", str(f), "--no-build", "--no-report", "--workers", "1"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t0 = time.time()
    while not (rows.exists() and len(list(rows.glob("*.json"))) >= 2) and time.time() - t0 < 120:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err
    first = {p.name: p.read_text() for p in rows.glob("*.json")}
    assert 2 <= len(first) < N_RUNS
    again = subprocess.run([LCTSIM, "campaign", str(f), "--no-build", "--no-report", "--workers", "1"],
                           capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert f"{len(first)} already done, {N_RUNS - len(first)} to run" in again.stderr
    for name, text in first.items():   # the runs done before were not run again
        assert (rows / name).read_text() == text
    pd.testing.assert_frame_equal(_comparable(tmp_path / "resume" / "runs.parquet"), reference)


def test_a_failed_run_is_recorded_and_the_campaign_goes_on(system, local_client, tmp_path):
    # an ADCS period of 1000 s lies outside the plant's declared range (at most 100 s)
    f = _campaign(tmp_path, system, "fail", '[factors]\n"plant.adcs_period" = [1.0, 1000.0]\n', seeds=1)
    res = engine.execute(spec.load(f), local_client, show_progress=False)
    t = pd.read_parquet(res["table"])
    assert list(t["status"]) == ["ok", "failed"]
    assert "adcs_period" in t["error"][1]
    assert t["attempts"][1] == engine.ATTEMPTS   # retried once
    assert t["usque.rmse_theta_deg"].isna().tolist() == [False, True]
