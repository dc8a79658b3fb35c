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


class _TaskLog:
    """Worker plugin: a marker file when a task starts executing on the worker and when it ends
    (``<dask key>@<worker port>.start`` / ``.done``): the worker's own log of what it ran."""

    name = "test-task-log"

    def __init__(self, folder: str):
        self.folder, self.port = folder, ""

    def setup(self, worker):
        self.port = worker.address.rsplit(":", 1)[1]

    def teardown(self, worker):
        pass

    def transition(self, key, start, finish, **kwargs):
        if finish == "executing":
            Path(self.folder, f"{key}@{self.port}.start").touch()
        elif start == "executing":
            Path(self.folder, f"{key}@{self.port}.done").touch()


def _marks(folder: Path, suffix: str) -> set[tuple[str, str]]:
    return {tuple(p.name[: -len(suffix)].split("@")) for p in folder.glob(f"*{suffix}")}


def test_cluster_over_tcp_survives_a_killed_worker(system, reference, tmp_path):
    """A worker is killed while it runs a campaign's run (its own task log says the run started
    there and never ended); the scheduler gives that run to the other worker, which runs it
    again; the table holds every run once and equals the LocalCluster's."""
    import cloudpickle
    from distributed import Client, WorkerPlugin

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
        client = Client(address, timeout="30s")
        client.wait_for_workers(2, timeout=60)
        port = {pid: a.rsplit(":", 1)[1] for a, pid in client.run(os.getpid).items()}
        victim, survivor = port[workers[1].pid], port[workers[0].pid]
        log = tmp_path / "tasklog"
        log.mkdir()
        cloudpickle.register_pickle_by_value(sys.modules[__name__])
        try:
            client.register_plugin(type("TaskLog", (_TaskLog, WorkerPlugin), {})(str(log)), name=_TaskLog.name)
        finally:
            cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
        c = spec.load(_campaign(tmp_path, system, "tcp"))
        out = {}
        th = threading.Thread(target=lambda: out.update(engine.execute(c, client, show_progress=False)))
        th.start()
        t0 = time.time()
        while time.time() - t0 < 120:   # until the victim is in the middle of a run
            running = {k for k, w in _marks(log, ".start") - _marks(log, ".done") if w == victim}
            if running:
                break
            time.sleep(0.02)
        workers[1].send_signal(signal.SIGKILL)
        workers[1].wait()
        th.join(timeout=300)
        client.close()
        assert not th.is_alive()
        # the run the victim had started never ended there ...
        cut = {k for k, w in _marks(log, ".start") - _marks(log, ".done") if w == victim}
        assert cut, "the victim was not running a task when it was killed"
        assert cut <= running
        # ... and was started again, and finished, on the survivor
        assert cut <= {k for k, w in _marks(log, ".done") if w == survivor}
        got_raw = pd.read_parquet(out["table"])
        for k in cut:
            run_key = k.split("-")[1]
            assert (got_raw["key"] == run_key).sum() == 1
            assert got_raw.loc[got_raw["key"] == run_key, "worker"].item().endswith(f":{survivor}")
        assert out["ok"] == N_RUNS and out["failed"] == 0
        got = _comparable(out["table"])
        assert got["key"].is_unique and len(got) == N_RUNS
        pd.testing.assert_frame_equal(got, reference)
        assert len(list((c.out / "rows").glob("*.json"))) == N_RUNS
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
    for name, text in first.items():   # the runs done before were not run again (their wall times, workers kept)
        assert (rows / name).read_text() == text
    table = pd.read_parquet(tmp_path / "resume" / "runs.parquet")
    assert set(table["key"]) == {p.stem for p in rows.glob("*.json")} and len(table) == N_RUNS
    assert (table["attempts"] == 1).all()   # each missing run ran once, none twice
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
