"""The campaign file and its design.

A campaign file (TOML) names::

    system = "../fmus/dynamic.ssp"      # an .ssp (or .ssd), relative to the campaign file
    parameter_set = "{regime}"          # optional; "{factor}" takes a factor's value
    duration_s = 400.0                  # simulated time per run, s
    window_s = 100.0                    # RMSEs over t >= window_s, s
    output = "../results/campaigns/x"   # results folder, relative to the campaign file
    seeds = 20                          # shorthand for the factor plant.seed = 1..20 (or a list)
    components = ["plant", "usque"]     # optional: the components to run (default all)
    metrics = ["rmse_theta_deg"]        # optional: keep only these metrics (default all)
    record = false                      # also keep each run's recording (runs/<key>.parquet)

    [design]
    kind = "full"                       # full factorial, or "lhs" (Latin hypercube)
    samples = 16                        # lhs: points drawn for the distribution factors
    seed = 0                            # lhs: seed of the draw

    [set]                               # start values of every run ("*.var": every component)
    "plant.control_mode" = 0

    [factors]                           # COMPONENT.VARIABLE (a start value) or a plain label
    regime = ["dynamic", "nominal"]     # a list: its values (crossed with every other list)
    "*.tuning" = [0, 1]
    "usque,usquesd.reset" = [true, false]   # one factor, the same value for several components
    "plant.mag_noise" = { uniform = [5e-9, 5e-8] }      # lhs only: uniform, loguniform
    rate = { loguniform = [0.001, 0.3] }

    [derived]                           # start values computed from the factors
    "plant.omega0[1]" = "rate / sqrt(3)"

A label factor (no dot) is recorded in the table and usable in ``parameter_set`` and ``[derived]``;
a ``COMPONENT.VARIABLE`` factor is a start value, checked against the FMU's model description
like ``lctsim run --set``; its COMPONENT may be ``*`` (every component that has the variable) or
a comma-separated list of components that all take the value. A run's key is the SHA-256 of
everything that determines its numbers (the system file's own hash, the parameter set, every
start value, the times and the columns).
"""

from __future__ import annotations

import ast
import hashlib
import itertools
import json
import math
import operator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import tomllib

DISTRIBUTIONS = ("uniform", "loguniform")
_KEYS = {"system", "parameter_set", "duration_s", "window_s", "output", "seeds", "components", "metrics",
         "record", "design", "set", "factors", "derived", "description", "name", "title"}


class CampaignError(ValueError):
    """A campaign file that cannot give a campaign (one line for the user)."""


@dataclass
class Run:
    index: int
    key: str
    factors: dict
    """Factor name -> value (labels and start values, then the derived values)."""
    parameter_set: str | None
    overrides: dict
    """Component -> {variable: value}, as ``orchestrator.master.RunConfig.overrides``."""


@dataclass
class Campaign:
    path: Path
    text: str
    system: Path
    out: Path
    duration_s: float
    window_s: float
    parameter_set: str | None = None
    components: list[str] | None = None
    metrics: list[str] | None = None
    record: bool = False
    design: dict = field(default_factory=dict)
    fixed: dict = field(default_factory=dict)
    factors: dict = field(default_factory=dict)
    derived: dict = field(default_factory=dict)
    title: str = ""

    @property
    def factor_names(self) -> list[str]:
        return list(self.factors) + list(self.derived)


def _resolve(base: Path, p: str) -> Path:
    q = Path(p).expanduser()
    return q if q.is_absolute() else (base / q).resolve()


def load(path: Path, out: Path | None = None) -> Campaign:
    """Read and check a campaign file."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise CampaignError(f"{path}: {err.strerror}") from None
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise CampaignError(f"{path}: not TOML: {err}") from None
    unknown = sorted(set(d) - _KEYS)
    if unknown:
        raise CampaignError(f"{path}: unknown key(s) {', '.join(unknown)} (known: {', '.join(sorted(_KEYS))})")
    for k in ("system", "duration_s"):
        if k not in d:
            raise CampaignError(f"{path}: '{k}' is missing")
    base = path.parent
    duration = _number(d["duration_s"], "duration_s", path)
    window = _number(d.get("window_s", min(200.0, duration / 4)), "window_s", path)
    if not (duration > 0 and 0 <= window < duration):
        raise CampaignError(f"{path}: need duration_s > 0 and 0 <= window_s < duration_s, got {duration:g}, {window:g}")
    factors = dict(d.get("factors", {}))
    seeds = d.get("seeds")
    if seeds is not None:
        if isinstance(seeds, int) and not isinstance(seeds, bool) and seeds >= 1:
            seeds = list(range(1, seeds + 1))
        if not (isinstance(seeds, list) and seeds and all(isinstance(s, int) for s in seeds)):
            raise CampaignError(f"{path}: 'seeds' must be a positive count or a list of integers")
        factors = {"plant.seed": seeds, **factors}
    design = dict(d.get("design", {}))
    kind = design.setdefault("kind", "full")
    if kind not in ("full", "lhs"):
        raise CampaignError(f"{path}: design.kind must be 'full' or 'lhs', got {kind!r}")
    for name, spec in factors.items():
        if isinstance(spec, list):
            if not spec:
                raise CampaignError(f"{path}: factor {name!r} has no values")
        elif isinstance(spec, dict) and len(spec) == 1 and next(iter(spec)) in DISTRIBUTIONS:
            (dist, lim), = spec.items()
            if kind != "lhs":
                raise CampaignError(f"{path}: factor {name!r} is a distribution: it needs design.kind = 'lhs'")
            if not (isinstance(lim, list) and len(lim) == 2 and all(isinstance(x, int | float) for x in lim)
                    and lim[0] < lim[1] and (dist != "loguniform" or lim[0] > 0)):
                raise CampaignError(f"{path}: factor {name!r}: {dist} needs [low, high] with low < high"
                                    + (" and low > 0" if dist == "loguniform" else ""))
        else:
            raise CampaignError(f"{path}: factor {name!r} must be a list of values or "
                                f"{{uniform|loguniform = [low, high]}}")
    if kind == "lhs":
        n = design.get("samples")
        if not isinstance(n, int) or n < 1:
            raise CampaignError(f"{path}: design.samples must be a positive integer for a Latin hypercube")
    derived = dict(d.get("derived", {}))
    for name, expr in derived.items():
        if "." not in name:
            raise CampaignError(f"{path}: derived {name!r} must be COMPONENT.VARIABLE")
        _expr(expr, {k: 1.0 for k in factors}, f"{path}: derived {name!r}")
    fixed = dict(d.get("set", {}))
    for name in list(fixed) + [f for f in factors if "." in f]:
        comp, _, var = name.partition(".")
        if not var or not all(comp.split(",")):
            raise CampaignError(f"{path}: {name!r} is not COMPONENT.VARIABLE (or COMPONENT,COMPONENT.VARIABLE)")
    out = out or _resolve(base, d.get("output", f"../results/campaigns/{path.stem}"))
    return Campaign(path, text, _resolve(base, d["system"]), Path(out), duration, window, d.get("parameter_set"),
                    d.get("components"), d.get("metrics"), bool(d.get("record", False)), design, fixed, factors,
                    derived, d.get("title", path.stem))


def _number(x, what, path) -> float:
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
        raise CampaignError(f"{path}: '{what}' must be a finite number, got {x!r}")
    return float(x)


_OPS = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.Div: operator.truediv,
        ast.Pow: operator.pow, ast.USub: operator.neg, ast.UAdd: operator.pos}
_FUNCS = {"sqrt": math.sqrt, "log10": math.log10, "exp": math.exp, "abs": abs}


def _expr(text: str, names: dict, where: str) -> float:
    """A small arithmetic expression of factor values (+ - * / **, sqrt, log10, exp, abs)."""
    def ev(n):
        if isinstance(n, ast.Expression):
            return ev(n.body)
        if isinstance(n, ast.Constant) and isinstance(n.value, int | float):
            return n.value
        if isinstance(n, ast.Name) and n.id in names:
            return names[n.id]
        if isinstance(n, ast.BinOp) and type(n.op) in _OPS:
            return _OPS[type(n.op)](ev(n.left), ev(n.right))
        if isinstance(n, ast.UnaryOp) and type(n.op) in _OPS:
            return _OPS[type(n.op)](ev(n.operand))
        if isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id in _FUNCS and len(n.args) == 1:
            return _FUNCS[n.func.id](ev(n.args[0]))
        raise CampaignError(f"{where}: {ast.unparse(n)!r} is not a number, a factor or + - * / ** sqrt log10 exp abs")
    if not isinstance(text, str):
        raise CampaignError(f"{where}: an expression must be a string")
    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError:
        raise CampaignError(f"{where}: {text!r} is not an expression") from None
    try:
        return float(ev(tree))
    except (ArithmeticError, ValueError, TypeError) as err:
        raise CampaignError(f"{where}: {text!r}: {err}") from None


def points(c: Campaign) -> list[dict]:
    """The design: one dict of factor values per run (lists crossed; distributions by LHS)."""
    lists = {k: v for k, v in c.factors.items() if isinstance(v, list)}
    dists = {k: v for k, v in c.factors.items() if isinstance(v, dict)}
    grid = [dict(zip(lists, combo)) for combo in itertools.product(*lists.values())] or [{}]
    if not dists:
        return grid
    from scipy.stats import qmc

    u = qmc.LatinHypercube(d=len(dists), seed=int(c.design.get("seed", 0))).random(int(c.design["samples"]))
    samples = []
    for row in u:
        s = {}
        for x, (k, spec) in zip(row, dists.items()):
            (dist, (lo, hi)), = spec.items()
            s[k] = lo + x * (hi - lo) if dist == "uniform" else math.exp(math.log(lo) + x * math.log(hi / lo))
        samples.append(s)
    return [{**g, **s} for s in samples for g in grid]


def file_hash(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def runs(c: Campaign, system_hash: str, outputs: list[str] | None) -> list[Run]:
    """Every run of the campaign, with its key."""
    out = []
    for i, p in enumerate(points(c)):
        values = dict(p)
        overrides = point_overrides(c, p)
        env = {k.replace(".", "_"): v for k, v in p.items() if isinstance(v, int | float) and not isinstance(v, bool)}
        env.update({k: v for k, v in p.items() if isinstance(v, int | float) and not isinstance(v, bool)})
        for name, expr in c.derived.items():
            x = _expr(expr, env, f"{c.path}: derived {name!r}")
            _set(overrides, name, x)
            values[name] = x
        ps = c.parameter_set.format(**p) if c.parameter_set else None
        ident = {"system": system_hash, "parameter_set": ps, "overrides": overrides, "duration_s": c.duration_s,
                 "window_s": c.window_s, "components": c.components, "outputs": outputs}
        key = hashlib.sha256(json.dumps(ident, sort_keys=True, default=_plain).encode()).hexdigest()[:20]
        out.append(Run(i, key, values, ps, overrides))
    keys = [r.key for r in out]
    if len(set(keys)) != len(keys):
        raise CampaignError(f"{c.path}: the design repeats a run (two points give the same parameter set)")
    return out


def point_overrides(c: Campaign, values: dict) -> dict:
    """The component overrides of one design point: the campaign's fixed ``[set]`` values, then the
    point's component factors (``comp.var``; the others are not parameters)."""
    overrides: dict = {}
    for name, v in c.fixed.items():
        _set(overrides, name, v)
    for name, v in values.items():
        if "." in name:
            _set(overrides, name, v)
    return overrides


def _set(overrides: dict, name: str, value) -> None:
    """``COMPONENT.VARIABLE`` (COMPONENT: a name, ``*`` or ``a,b``) = value into ``overrides``."""
    comps, _, var = name.partition(".")
    for comp in comps.split(","):
        overrides.setdefault(comp.strip(), {})[var] = value


def reset_of(overrides: dict, component: str) -> bool | None:
    """The ``reset`` start value a run gives ``component`` (None: the parameter set's)."""
    for key in (component, "*"):
        if "reset" in overrides.get(key, {}):
            return bool(overrides[key]["reset"])
    return None


def _plain(x):
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(type(x))
