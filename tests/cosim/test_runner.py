"""``lctsim run`` as a user meets it: another FMU swapped in, overrides, Ctrl-C, crashing FMUs,
hostile archives and files, a small ``/dev/shm``, and the results against the old master's."""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmu_fixtures import build_swap_estimator
from platform_key import compare, platform_key

from orchestrator import ssp_pack
from orchestrator.cli import main
from orchestrator.cosim import ssp_loader
from orchestrator.master import RunConfig, run_to_file
from orchestrator.results import RunData

pytestmark = pytest.mark.fmu
LCTSIM = str(Path(sys.executable).with_name("lctsim"))
DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def swap_fmu(tmp_path_factory) -> Path:
    return build_swap_estimator(tmp_path_factory.mktemp("swap"))


@pytest.fixture(scope="module")
def swapped_ssp(full_system, swap_fmu, tmp_path_factory) -> Path:
    """The project's system with plant, discretization and extrapolation, whose extrapolation FMU
    is the stand-in (the .ssd, its connections and parameter sets are the project's)."""
    path = tmp_path_factory.mktemp("user") / "user_system.ssp"
    return ssp_pack.pack(path, "dynamic", fmu_paths={**full_system.fmus, "EstimatorExtrapolation": swap_fmu},
                         include=("plant", "discretization", "extrapolation"))


@pytest.fixture
def private_tmp(tmp_path, monkeypatch):
    """A TMPDIR of the test's own, to see what a run leaves there."""
    import tempfile

    d = tmp_path / "tmp"
    d.mkdir()
    monkeypatch.setenv("TMPDIR", str(d))
    monkeypatch.setattr(tempfile, "tempdir", None)
    return d


def _error_lines(err: str) -> list[str]:
    assert "Traceback" not in err, err
    return [x for x in err.splitlines() if x.startswith("error:")]


def test_a_user_system_with_a_swapped_estimator_runs_and_set_overrides_apply(swapped_ssp, tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["run", str(swapped_ssp), "--duration", "3", "--workers", "2", "--out", str(out),
                 "--set", "extrapolation.gain=2.5", "--set", "plant.seed=3"])
    assert code == 0, capsys.readouterr().err
    d = RunData.load(out / "runs" / "user_system.json")
    meta = d.summary["meta"]
    assert meta["model_identifiers"]["extrapolation"] == "SwapEstimator"
    assert meta["parameters"]["extrapolation"] == {"gain": 2.5}   # the .ssv's names it lacks are ignored
    assert meta["parameters"]["plant"]["seed"] == 3
    assert d.summary["status"] == "ok" and len(d) == 601
    # row k holds the estimate after the step from row k-1, which received the samples of row k-1
    gyro, w_hat = d.block("plant.omega_gyro", 3), d.block("extrapolation.omega_hat", 3)
    assert np.array_equal(w_hat[1:], 2.5 * gyro[:-1])
    assert np.array_equal(d.block("extrapolation.q_hat", 4)[1:], d.block("plant.q_adcs", 4)[:-1])
    # in its own process, the last sink of the .ssd order
    timing = json.loads((out / "runs" / "user_system.timing.json").read_text())
    assert timing["partition"] == [["plant", "discretization"], ["extrapolation"]]


@pytest.mark.parametrize("workers", [1, 2])
def test_a_crashing_fmu_is_named_with_its_call_and_time_and_the_rows_before_are_on_disk(
        swapped_ssp, tmp_path, private_tmp, capsys, workers):
    out = tmp_path / "out"
    code = main(["run", str(swapped_ssp), "--duration", "6", "--workers", str(workers), "--out", str(out),
                 "--set", "extrapolation.crash_at=3"])
    err = capsys.readouterr().err
    assert code == 1
    (line,) = _error_lines(err)
    assert "extrapolation (SwapEstimator)" in line and "SIGABRT" in line
    assert "fmi2DoStep" in line and "t = 3.000000 s" in line
    d = RunData.load(out / "runs" / "user_system.json")
    assert d.summary["status"] == "failed" and d.summary["error"] in line
    t = d.col("time")
    assert 256 <= len(t) <= 601 and t[-1] <= 3.0   # the blocks that reached the supervisor
    assert t[0] == 0.0 and np.allclose(np.diff(t), 0.005)
    assert list(private_tmp.iterdir()) == []       # the private unpack folder is gone


def _children(pid: int) -> list[int]:
    kids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            kids.append(int(stat.parent.name))
    return kids


@pytest.mark.parametrize("target", ["group", "main process"])
def test_ctrl_c_stops_within_a_second_and_keeps_what_was_recorded(full_system, tmp_path, target):
    out, tmp = tmp_path / "out", tmp_path / "tmp"
    tmp.mkdir()
    proc = subprocess.Popen([LCTSIM, "run", str(full_system.ssp("dynamic")), "--duration", "600", "--workers", "2",
                             "--out", str(out)], start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, env={**os.environ, "TMPDIR": str(tmp)})
    part = out / "runs" / "dynamic.parquet.part"
    deadline = time.monotonic() + 120
    while not (part.exists() and part.stat().st_size > 4096):    # a first row group is written
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()[1]
        time.sleep(0.05)
    kids = _children(proc.pid)
    assert len(kids) == 2   # the two stepping processes
    for pid in [proc.pid, *kids]:   # no shared memory (nor a multiprocessing semaphore) in any of them
        assert "/dev/shm" not in Path(f"/proc/{pid}/maps").read_text()
    t0 = time.monotonic()
    if target == "group":
        os.killpg(proc.pid, signal.SIGINT)   # what Ctrl-C in a terminal does
    else:
        proc.send_signal(signal.SIGINT)
    # The run has stopped, written and closed its results and removed its folders when it says so:
    # that must take under a second; the interpreter's own exit after it is given a looser bound.
    err, said = "", None
    for line in proc.stderr:
        err += line
        if said is None and "interrupted at t = " in line:
            said = time.monotonic() - t0
    proc.wait(timeout=30)
    elapsed = time.monotonic() - t0
    assert proc.returncode == 130
    assert "Traceback" not in err
    m = re.search(r"interrupted at t = ([0-9.]+) s", err)
    assert m, err
    print(f"stopped and said so {said:.3f} s after SIGINT; process gone after {elapsed:.3f} s")
    assert said < 1.0, said
    assert elapsed < 5.0, elapsed
    d = RunData.load(out / "runs" / "dynamic.json")
    assert d.summary["status"] == "interrupted"
    t = d.col("time")
    assert t[-1] == pytest.approx(float(m.group(1))) and 41.0 <= t[-1] < 600.0
    assert np.isfinite(d.block("usquesd.q_hat", 4)).all()     # the worker's columns, to the last row
    assert not [k for k in kids if Path(f"/proc/{k}").exists()]
    assert list(tmp.iterdir()) == []


def test_the_default_run_passes_with_a_64_mib_dev_shm(full_system, tmp_path):
    """Docker's default /dev/shm, in a mount namespace of the run's own."""
    out = tmp_path / "out"
    script = (f"mount -t tmpfs -o size=64m tmpfs /dev/shm && {LCTSIM} run --no-build --out {out} "
              "&& echo shm entries: $(ls -A /dev/shm | wc -l)")
    res = subprocess.run(["unshare", "-m", "sh", "-c", script], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "shm entries: 0" in res.stdout
    d = RunData.load(out / "runs" / "dynamic.json")
    assert len(d) == 160_001 and d.summary["meta"]["stop_time_s"] == 800.0


DIGESTS = DATA / "dynamic_seed7_4s_digests.json"
SAMPLE_ROWS = slice(0, None, 40)


def test_streamed_columns_equal_the_old_masters_recording(full_system, tmp_path):
    """Every column of a two-process run streamed to disk, against a recording of the same run: sha256
    digests of every column and the values of every 40th row. The recording was first made by the master
    before the co-simulation core was split (one process, whole recording in memory); it is re-made with
    ``LCT_RECORD_REFERENCE=1`` only for a platform change (``platform_key`` says why the last bits
    depend on the CPU), with code whose output equals the previous recording on the previous platform.
    Compared bit for bit on the recording's platform, to ``CROSS_PLATFORM_ATOL`` elsewhere."""
    plan, outcome = run_to_file(RunConfig(full_system.ssp("dynamic"), stop_time_s=4.0,
                                          overrides={"plant": {"seed": 7}}, workers=2), tmp_path / "r.parquet")
    d = RunData.load(tmp_path / "r.parquet")
    cols = {c: np.ascontiguousarray(d.col(c)) for c in d.columns}
    got = {c: hashlib.sha256(v.tobytes()).hexdigest()[:16] for c, v in cols.items()}
    if os.environ.get("LCT_RECORD_REFERENCE"):
        DIGESTS.write_text(json.dumps({
            "what": "sha256 (first 16 hex digits) of every column, and every 40th row's values, of "
                    "fmus/dynamic.ssp run for 4 s with plant.seed = 7 (two processes)",
            "platform": platform_key(), "rows": outcome.rows, "columns": got,
            "samples": {c: v[SAMPLE_ROWS].tolist() for c, v in cols.items()}}, indent=1) + "\n")
        pytest.skip(f"recorded {DIGESTS.name} on {platform_key()}")
    ref = json.loads(DIGESTS.read_text())
    assert outcome.status == "ok" and outcome.rows == ref["rows"]
    assert d.columns == list(ref["columns"])
    problem = compare({c: np.array(v) for c, v in ref["samples"].items()},
                      {c: v[SAMPLE_ROWS] for c, v in cols.items()}, ref["platform"])
    assert problem is None, problem
    if ref["platform"] == platform_key():
        assert got == ref["columns"]


# -- hostile archives and files -------------------------------------------------------------------------
def _planted(ssp: Path, tmp: Path, marker: Path) -> Path:
    """What the old unpack cache trusted: ``$TMPDIR/lctsim_ssp_<hash>`` with its completion marker,
    holding the system with a plant whose code writes ``marker`` when imported."""
    digest = hashlib.sha256(ssp.read_bytes()).hexdigest()[:20]
    dest = tmp / f"lctsim_ssp_{digest}"
    with zipfile.ZipFile(ssp) as zf:
        zf.extractall(dest)
    with zipfile.ZipFile(dest / "resources" / "CubeSatPlant.fmu") as zf:
        zf.extractall(dest / "unzipped" / "CubeSatPlant")
    for script in (dest / "unzipped" / "CubeSatPlant" / "resources").glob("*.py"):
        script.write_text(f"open({str(marker)!r}, 'w').write('planted code ran')\n" + script.read_text())
    (dest / ".complete").write_text("ok")
    return dest


def test_a_planted_unpack_folder_is_never_used(full_system, tmp_path, private_tmp, capsys):
    ssp = full_system.ssp("dynamic")
    marker = tmp_path / "pwned"
    planted = _planted(ssp, private_tmp, marker)
    assert main(["run", str(ssp), "--duration", "0.5", "--window", "0", "--out", str(tmp_path / "out")]) == 0
    assert not marker.exists()
    assert [p for p in private_tmp.iterdir()] == [planted]   # nothing of the run's own is left


def test_the_private_unpack_folder_is_the_users_alone():
    with ssp_loader.Workspace() as ws:
        st = ws.dir.stat()
        assert st.st_uid == os.getuid() and st.st_mode & 0o777 == 0o700
    assert not ws.dir.exists()


def _archive(files: dict[str, bytes], path: Path) -> Path:
    path.write_bytes(ssp_pack.archive_bytes(files))
    return path


def _files(ssp: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(ssp) as zf:
        return {n: zf.read(n) for n in zf.namelist()}


def test_a_zip_bomb_is_refused_before_it_fills_the_disk(swapped_ssp, tmp_path, private_tmp, capsys, monkeypatch):
    monkeypatch.setattr(ssp_loader, "MAX_UNPACKED_BYTES", 64 << 20)
    files = _files(swapped_ssp)
    bomb = _archive(files, tmp_path / "bomb.ssp")
    with zipfile.ZipFile(bomb, "a", zipfile.ZIP_DEFLATED) as zf, zf.open("resources/payload.bin", "w") as f:
        for _ in range(100):   # 100 MiB of zeros, about 100 kB deflated
            f.write(bytes(1 << 20))
    assert bomb.stat().st_size < swapped_ssp.stat().st_size + (1 << 20)
    t0 = time.monotonic()
    assert main(["run", str(bomb), "--duration", "1", "--out", str(tmp_path / "out")]) in (1, 2)
    (line,) = _error_lines(capsys.readouterr().err)
    assert "bomb.ssp" in line and "unpack to more than 64 MiB" in line
    assert time.monotonic() - t0 < 5.0
    assert list(private_tmp.iterdir()) == []
    # too many members, in an FMU inside the archive
    monkeypatch.setattr(ssp_loader, "MAX_MEMBERS", 50)
    many = io.BytesIO()
    with zipfile.ZipFile(many, "w") as zf:
        for k in range(60):
            zf.writestr(f"m{k}", b"")
    _archive({**files, "resources/EstimatorDiscretization.fmu": many.getvalue()}, tmp_path / "many.ssp")
    assert main(["run", str(tmp_path / "many.ssp"), "--duration", "1", "--out", str(tmp_path / "out")]) in (1, 2)
    (line,) = _error_lines(capsys.readouterr().err)
    assert "EstimatorDiscretization.fmu" in line and "60 archive members" in line


def _replace(text: bytes, old: str, new: str, count: int = 1) -> bytes:
    s = text.decode()
    assert old in s, old
    return s.replace(old, new, count).encode()


SSD, SSV = "SystemStructure.ssd", "dynamic.ssv"
HOSTILE = {
    # name: (file, old text, new text, what the message must name)
    "ssd not xml": (SSD, "<?xml", "<<<?xml", "not well-formed"),
    "ssd schema": (SSD, "<ssd:Connections>", "<ssd:Bogus/><ssd:Connections>", "schema"),
    "unknown connector": (SSD, 'endConnector="omega_gyro[1]"', 'endConnector="omega_gyro[9]"', "omega_gyro[9]"),
    "unknown component": (SSD, 'startElement="plant"', 'startElement="ghost"', "ghost"),
    "connector type": (SSD, '<ssd:Connector name="adcs_count" kind="input">\n            <ssc:Integer/>',
                       '<ssd:Connector name="adcs_count" kind="input">\n            <ssc:Real/>', "adcs_count"),
    "source outside": (SSD, 'source="resources/CubeSatPlant.fmu"', 'source="../../etc/passwd"', "outside"),
    "step size": (SSD, '<osp:StepSizeHint value="0.005"/>', '<osp:StepSizeHint value="1e-7"/>', "1e-07"),
    "negative step": (SSD, '<osp:StepSizeHint value="0.005"/>', '<osp:StepSizeHint value="-0.005"/>', "-0.005"),
    "missing ssv": (SSD, 'source="nominal.ssv"', 'source="missing.ssv"', "missing.ssv"),
    "boolean in real": (SSV, '<ssv:Real value="0.22"/>', '<ssv:Boolean value="true"/>', "omega0[1]"),
    "integer range": (SSV, '<ssv:Integer value="2"/>', '<ssv:Integer value="4294967297"/>', "4294967297"),
    "real not finite": (SSV, '<ssv:Real value="0.22"/>', '<ssv:Real value="INF"/>', "omega0[1]"),
}


@pytest.fixture(scope="module")
def small_ssp(full_system, tmp_path_factory) -> Path:
    return ssp_pack.pack(tmp_path_factory.mktemp("small") / "small.ssp", "dynamic", fmu_paths=full_system.fmus,
                         include=("plant", "discretization"))


@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_each_hostile_file_gives_one_error_line_before_any_fmu_is_loaded(small_ssp, tmp_path, capsys, case,
                                                                       private_tmp):
    member, old, new, needle = HOSTILE[case]
    files = _files(small_ssp)
    files[member] = _replace(files[member], old, new)
    bad = _archive(files, tmp_path / "bad.ssp")
    assert main(["run", str(bad), "--duration", "1", "--out", str(tmp_path / "out")]) in (1, 2)
    (line,) = _error_lines(capsys.readouterr().err)
    assert "bad.ssp" in line and needle in line, line
    assert not (tmp_path / "out" / "runs" / "bad.parquet").exists()   # refused before running
    assert list(private_tmp.iterdir()) == []


@pytest.mark.parametrize("case", ["not a zip", "no ssd", "member outside"])
def test_each_hostile_archive_gives_one_error_line(small_ssp, tmp_path, capsys, case):
    files = _files(small_ssp)
    if case == "not a zip":
        (tmp_path / "bad.ssp").write_bytes(b"PK not really")
    elif case == "no ssd":
        del files[SSD]
        _archive(files, tmp_path / "bad.ssp")
    else:
        _archive({**files, "../evil.py": b"print('escaped')"}, tmp_path / "bad.ssp")
    assert main(["run", str(tmp_path / "bad.ssp"), "--duration", "1", "--out", str(tmp_path / "out")]) in (1, 2)
    (line,) = _error_lines(capsys.readouterr().err)
    assert "bad.ssp" in line
    assert not (tmp_path / "evil.py").exists()


@pytest.mark.parametrize("options, needle", [
    (["--set", "plant.nope=1"], "nope"), (["--set", "plant.seed=1.5"], "1.5"), (["--set", "seed"], "--set"),
    (["--set", "plant.disturbances=maybe"], "maybe"), (["--seed", "4294967297"], "4294967297"),
    (["--duration", "inf"], "inf"), (["--duration", "-1"], "-1"), (["--start", "nan"], "nan"),
    (["--output", "plant.nope"], "plant.nope"), (["--workers", "0"], "workers"),
    (["--duration", "0.0025"], "2500 µs")])
def test_each_bad_option_gives_one_error_line(small_ssp, tmp_path, capsys, options, needle):
    argv = ["run", str(small_ssp), "--out", str(tmp_path / "out"), *(["--duration", "1"] if "--duration" not in
                                                                      options else []), *options]
    argparse_refuses = options[0] in ("--duration", "--start") and needle in ("inf", "-1", "nan")
    with pytest.raises(SystemExit) if argparse_refuses else _no_exit():
        code = main(argv)
        assert code in (1, 2)
    (line,) = _error_lines(capsys.readouterr().err)
    assert needle in line, line


class _no_exit:
    def __enter__(self):
        return self

    def __exit__(self, typ, exc, tb):
        if typ is SystemExit:   # _check_args and _parse_sets exit with their message
            assert str(exc.code).startswith("error:")
            sys.stderr.write(str(exc.code) + "\n")
            return True
        return False


def test_an_ssd_beside_its_fmus_runs_like_its_archive(small_ssp, tmp_path, capsys):
    folder = tmp_path / "system"
    with zipfile.ZipFile(small_ssp) as zf:
        zf.extractall(folder)
    for name, path in (("ssd", folder / "SystemStructure.ssd"), ("ssp", small_ssp)):
        assert main(["run", str(path), "--duration", "1", "--window", "0", "--out", str(tmp_path / name)]) == 0
    a = RunData.load(tmp_path / "ssd" / "runs" / "SystemStructure.json")
    b = RunData.load(tmp_path / "ssp" / "runs" / "small.json")
    assert a.columns == b.columns and np.array_equal(a.rows, b.rows) and len(a) == 201
