"""What a host outside this project needs to run the Python FMUs, and ``lctsim runtime DIR``.

The FMUs' binary (``orchestrator/wrapper/fmi2_python.c``) embeds the CPython of the build: in a
Python host it runs in the host's interpreter (which must be that CPython minor version, with the
packages below importable); in any other host it starts that interpreter itself. It is linked
against the build's shared libpython by absolute path (an rpath), and ``PYTHONHOME`` defaults to
the build's ``sys.base_prefix``: a machine with that Python where it was needs only ``PYTHONPATH``
set to a folder holding the packages. ``PYTHONHOME`` must never be a virtual environment (CPython
does not start: ``No module named 'encodings'``); a venv's packages go into ``PYTHONPATH``.

``lctsim runtime DIR`` prepares such a folder: by default it installs the packages, at the
versions the FMUs were built with, into ``DIR/site-packages`` (about 420 MB, with pip from the
package index or pip's cache); with ``--link`` it installs nothing and points ``PYTHONPATH`` at this
project's own environment instead. Either way it writes ``DIR/env.sh`` and prints the lines to set.
"""

from __future__ import annotations

import subprocess
import sys
import sysconfig
from importlib import metadata
from pathlib import Path

RUNTIME_PACKAGES = ("numpy", "scipy", "numba", "llvmlite", "pyIGRF14")
"""What the bundled code imports at run time (numba needs llvmlite); pythonfmu's Python part and
the project's packages travel inside each FMU."""


def python_build() -> dict:
    """The Python the FMUs are built with: version, prefixes, where its shared library is."""
    v = sys.version_info
    return {
        "version": f"{v.major}.{v.minor}.{v.micro}",
        "minor": f"{v.major}.{v.minor}",
        "base_prefix": sys.base_prefix,
        "libdir": sysconfig.get_config_var("LIBDIR") or "",
        "ldversion": sysconfig.get_config_var("LDVERSION") or f"{v.major}.{v.minor}",
        "shared": bool(sysconfig.get_config_var("Py_ENABLE_SHARED")),
        "include": sysconfig.get_paths()["include"],
    }


def package_versions() -> dict[str, str]:
    """Installed version of each run-time package (the versions the FMUs are built and tested with)."""
    out = {}
    for name in RUNTIME_PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "(not installed)"
    return out


def environment_lines(pythonpath: str) -> list[str]:
    py = python_build()
    return [f"export PYTHONHOME={py['base_prefix']}", f"export PYTHONPATH={pythonpath}"]


def host_documentation(model_identifier: str) -> str:
    """The text of an FMU's ``documentation/host.md``: what a tool needs to run it."""
    py = python_build()
    pkgs = package_versions()
    rows = "\n".join(f"| {name} | {ver} |" for name, ver in pkgs.items())
    return f"""# Running {model_identifier} in a tool

This FMU's model is Python code (in `resources/`) run by the FMU's own binary
(`binaries/linux64/{model_identifier}.so`, Linux x86-64 only) through an embedded CPython.

## What the host machine needs

- **CPython {py['minor']}** with its shared library (`libpython{py['ldversion']}.so.1.0`). The FMU
  was built with Python {py['version']} at `{py['base_prefix']}`: the binary finds
  `{py['libdir']}/libpython{py['ldversion']}.so.1.0` there by itself (no `LD_PRELOAD`). Another
  minor version does not work (numpy's binary modules are built per version).
- **These packages**, importable by that Python (the versions the FMU was built and tested with):

| Package | Version |
| --- | --- |
{rows}

## The environment to set

```sh
# a folder holding the packages above:
export PYTHONPATH=/path/to/site-packages
# the Python's prefix (never a virtual environment); optional where it is the one above:
export PYTHONHOME={py['base_prefix']}
```

On a machine where CPython {py['minor']} sits elsewhere, set `PYTHONHOME` to its prefix and add its
`lib` folder (the one holding `libpython{py['ldversion']}.so.1.0`) to `LD_LIBRARY_PATH`.

`lctsim runtime DIR` (in the project that built this FMU) prepares such a folder and prints these
lines. In a Python host (fmpy, ...) the FMU runs in the host's own interpreter: it needs the same
CPython minor version with the packages installed, and nothing to set.

## Behaviour a tool can rely on

- Every call with bad arguments (unknown value reference, wrong type, a variable that cannot be set
  in the current state, NULL arrays), a call in the wrong state and every unsupported function
  (FMU state, serialisation, derivatives, asynchronous steps) returns `fmi2Error` with a log
  message naming the call and the argument, and changes nothing.
- A step the model refuses returns `fmi2Discard` with a log message; the instance is as before the
  call and may step again.
- A failed start (Python or a package not found, a bad resource URI, another GUID) is logged through the logger
  callback and `fmi2Instantiate` returns NULL. Errors and warnings are always logged; other messages
  when logging is on.
- Any number of this project's FMUs of one build can be loaded one after another or side by side
  in one process; they share one interpreter. The interpreter is never shut down at unload.
"""


def make_runtime(folder: Path, link: bool = False, echo=print) -> list[str]:
    """Prepare ``folder`` for tools and return the environment lines (see the module docstring)."""
    folder = Path(folder).resolve()
    folder.mkdir(parents=True, exist_ok=True)
    if link:
        site = Path(sysconfig.get_paths()["purelib"])
        target = str(site)
    else:
        site = folder / "site-packages"
        pins = [f"{name}=={ver}" for name, ver in package_versions().items() if not ver.startswith("(")]
        echo(f"installing {' '.join(pins)} into {site}")
        subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--disable-pip-version-check",
                        "--no-warn-script-location", "--target", str(site), *pins], check=True)
        target = str(site)
    lines = environment_lines(target)
    (folder / "env.sh").write_text("# source this file before starting a tool that loads the FMUs\n"
                                   + "\n".join(lines) + "\n")
    return lines


def configure(p):
    p.add_argument("folder", type=Path, help="the runtime folder to prepare")
    p.add_argument("--link", action="store_true",
                   help="install nothing: point PYTHONPATH at this project's own environment")


def run(args) -> int:
    py = python_build()
    if not py["shared"]:
        print(f"error: this Python ({sys.executable}) has no shared libpython; the FMUs need one",
              file=sys.stderr)
        return 2
    try:
        lines = make_runtime(args.folder, link=args.link)
    except (OSError, subprocess.CalledProcessError) as exc:
        print(f"error: cannot prepare {args.folder}: {exc}", file=sys.stderr)
        return 1
    print(f"# runtime for the FMUs (CPython {py['minor']}); also in {Path(args.folder).resolve() / 'env.sh'}")
    print("\n".join(lines))
    return 0
