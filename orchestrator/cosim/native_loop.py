"""The compiled inner loop of the master (``loop.c``): its build and its ctypes mirror.

``lctsim build`` compiles ``loop.c`` with the system's C compiler into ``fmus/cosim_loop-<digest>.so``
(the digest covers the source, the flags and the compiler's version); a stepping process that finds
no library of the current digest compiles it itself (atomically: a temporary file renamed into
place, so two processes starting together both end with a whole library). The structures below
mirror ``loop.c``'s field by field; :mod:`.algorithm` fills them.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

SOURCE = Path(__file__).with_name("loop.c")
LIB_DIR = Path(__file__).resolve().parents[2] / "fmus"
CFLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-fvisibility=hidden", "-D_POSIX_C_SOURCE=199309L",
          "-Wall", "-Wextra", "-Werror")

EV_DONE, EV_BLOCK_FULL, EV_FEED_FULL, EV_FEED_NEED, EV_CHECK, EV_FAIL = range(6)

_p, _i64, _d = ctypes.c_void_p, ctypes.c_int64, ctypes.c_double


class SrcOp(ctypes.Structure):
    _fields_ = [("comp", _p), ("get_real", _p), ("get_int", _p), ("rvr", _p), ("nr", _i64), ("rbuf", _p),
                ("ivr", _p), ("ni", _i64), ("ibuf", _p), ("crumb", _i64), ("slot", _i64)]


class RecOp(ctypes.Structure):
    _fields_ = [("comp", _p), ("get_real", _p), ("vr", _p), ("n", _i64), ("col", _i64), ("crumb", _i64),
                ("slot", _i64)]


class SetOp(ctypes.Structure):
    _fields_ = [("comp", _p), ("set_real", _p), ("set_int", _p), ("gather", _p), ("nr", _i64), ("rvr", _p),
                ("rvals", _p), ("igather", _p), ("ni", _i64), ("ivr", _p), ("ivals", _p), ("int_sent", _p),
                ("sent_any", _i64), ("crumb", _i64), ("slot", _i64)]


class StepOp(ctypes.Structure):
    _fields_ = [("comp", _p), ("do_step", _p), ("h", _d), ("crumb", _i64), ("slot", _i64)]


class Phase(ctypes.Structure):
    _fields_ = [("read", _i64), ("record", _i64), ("nset", _i64), ("nstep", _i64), ("sets", _p), ("steps", _p)]


class Ctx(ctypes.Structure):
    _fields_ = [(n, _i64) for n in ("n_base", "hyper", "base", "t0_ticks", "check_every", "fed", "feeding",
                                    "head")] + [
        ("tick_s", _d), ("n_real_src", _i64), ("n_int_src", _i64), ("scratch", _p), ("iscratch", _p),
        ("block", _p), ("row_len", _i64), ("rows_per_block", _i64), ("feed", _p), ("feed_rows", _i64),
        ("feed_len", _i64), ("fin", _p), ("fin_n", _i64), ("fin_pos", _i64), ("srcs", _p), ("nsrc", _i64),
        ("recs", _p), ("nrec", _i64), ("sets", _p), ("steps", _p), ("phases", _p), ("crumb", _p),
        ("step_ns", _p), ("io_ns", _p), ("n_steps", _p),
        ("k", _i64), ("stage", _i64), ("brow", _i64), ("frow", _i64), ("rows_done", _i64),
        ("fail_call", _i64), ("fail_op", _i64), ("fail_status", _i64), ("fail_t", _d)]


def _digest(cc: str) -> str:
    h = hashlib.sha256(SOURCE.read_bytes())
    h.update(" ".join(CFLAGS).encode())
    h.update(subprocess.run([cc, "--version"], capture_output=True).stdout)
    return h.hexdigest()[:16]


def _cc() -> str:
    cc = shutil.which("cc")
    if cc is None:
        raise RuntimeError("no C compiler (cc) on PATH: it builds the master's loop")
    return cc


def library_path() -> Path:
    return LIB_DIR / f"cosim_loop-{_digest(_cc())}.so"


def build(force: bool = False) -> tuple[Path, bool]:
    """Compile ``loop.c`` unless the library of its digest exists; (path, rebuilt)."""
    cc = _cc()
    out = library_path()
    if out.is_file() and not force:
        return out, False
    LIB_DIR.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".cosim_loop-", suffix=".so", dir=LIB_DIR)
    os.close(fd)
    try:
        proc = subprocess.run([cc, *CFLAGS, str(SOURCE), "-o", tmp], capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"compiling {SOURCE.name} failed:\n{proc.stderr}")
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    for old in LIB_DIR.glob("cosim_loop-*.so"):
        if old != out:
            try:
                old.unlink()
            except OSError:
                pass
    return out, True


_RUN = None


def run_function():
    """``lct_cosim_run(ctx*)``, called with the GIL held (``PyDLL``)."""
    global _RUN
    if _RUN is None:
        path, _ = build()
        fn = ctypes.PyDLL(str(path)).lct_cosim_run
        fn.restype = ctypes.c_int
        fn.argtypes = [ctypes.POINTER(Ctx)]
        _RUN = fn
    return _RUN
