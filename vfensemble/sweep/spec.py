"""Sweep specs: a TOML file naming the base set, the model options, the run and the axes.

```toml
name = "default"
base = "nominal"            # nominal | a preset | a Wei subject id (params.resolve_base)
body = "moving"             # optional: override the base's options
aero = "global"
duration_ms = 200.0         # simulated time per member
dt_ms = 0.005               # RK4 step (default: simulate.DEFAULT_DT_MS)
fs_hz = 2000.0              # output rate
tail_ms = 100.0             # analysis window at the end of each run
sampling = "grid"           # grid (Cartesian product) | sobol | lhs (scipy.stats.qmc) | prior
members = 4096              # sobol / lhs / prior only
seed = 2012                 # sobol / lhs scrambling; prior: shard s draws from rng([seed, s])
prior = "population"        # prior only: a prior TOML (vfensemble/data/priors), no axes
shard_members = 256         # members per shard = one kernel launch

[[axes]]
key = "Q_R"                 # thesis eq. 2.18 on the right fold (params.apply_q)
lo = 0.55
hi = 1.0
count = 24                  # grid only; sobol/lhs sample [lo, hi]
spacing = "log"             # linear (default) | log

[[axes]]
key = "m_R_up"              # any params.parse_key key: field + fold/layer/segment selectors
mode = "factor"             # factor (default: multiplies the base) | absolute (replaces)
values = [0.8, 1.0, 1.2]    # explicit values instead of lo/hi/count

[map]
axes = ["Q_R", "ap"]        # the two sweep axes of the axis maps (default: the first two)
bins = [24, 24]             # cells of the (Q_lr, Q_ap) plane
```

Special axis keys (beside every parameter key):

- `Q_R`, `Q_L`: the frequency scaling of thesis eq. 2.18 on one fold (masses / Q,
  stiffnesses × Q, damping ratios kept), vectorized `params.apply_q`.
- `ap`, `ap_L`, `ap_R`: an anterior/posterior gradient g on both folds or one: segment i
  (0 ventral .. n-1 dorsal) of the fields in `fields` (default m and k) is multiplied by
  g^(i/(n-1) - 1/2), so that dorsal/ventral = g and Q^m_ap = Q^k_ap = max(g, 1/g)
  (docs/model.md, eq. 5.13) while the mean segment keeps its value.

`sampling = "prior"` draws every member from a population prior (`posterior.prior`) with a
seeded NumPy Generator per shard and takes no axes: each member's drawn latent values, its
camera observation's summary features (`posterior.observe`) and the usual member columns
go into the shard; duration_ms must hold the camera's frames (`Camera.simulate_ms`) and
fs_hz is the camera's frame rate (the analysis' rate; the simulation runs at the camera's
oversampled rate).

Axes apply in the order listed (factors commute; an absolute axis replaces what earlier
axes did to its selection).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ParameterError, SpecError
from ..model.params import (
    FIELD_NAMES,
    FIELDS,
    ParameterSet,
    parse_key,
    resolve_base,
    validate_values,
)
from .axis import AP_KEYS, Q_KEYS, Axis, apply_axes

SAMPLINGS = ("grid", "sobol", "lhs", "prior")
# Fields the anterior/posterior gradient may scale: per-segment, positive or non-negative.
AP_FIELDS = ("m", "k", "c", "kappa_s")
TOP_KEYS = {"name", "base", "body", "aero", "duration_ms", "dt_ms", "fs_hz", "tail_ms",
            "sampling", "members", "seed", "shard_members", "axes", "map", "prior"}
AXIS_KEYS = {"key", "name", "mode", "lo", "hi", "count", "values", "spacing", "fields"}
MAP_KEYS = {"axes", "bins"}
MAX_MEMBERS = 10**9
# Allowed Q (eq. 2.18) and anterior/posterior gradient g: f0 scales about as Q, so 0.1..10
# spans 18 Hz..1.8 kHz from the nominal 180 Hz, every voice and far beyond.
SCALE_RANGE = (0.1, 10.0)


@dataclass(frozen=True)
class SweepSpec:
    """A resolved sweep spec (every default filled in); `fingerprint` identifies it."""

    name: str
    base: str
    body: str
    aero: str
    duration_ms: float
    dt_ms: float
    fs_hz: float
    tail_ms: float
    sampling: str
    members: int
    seed: int
    shard_members: int
    axes: tuple[Axis, ...]
    map_axes: tuple[str, ...] = ()
    map_bins: tuple[int, int] = (24, 24)
    prior: str = ""  # sampling = "prior": the prior's name or TOML path
    source: str = field(default="", compare=False)

    def load_prior(self):
        """The `posterior.prior.Prior` of a prior sweep (SpecError otherwise)."""
        from ..posterior.prior import load_prior

        if self.sampling != "prior":
            raise SpecError(f"{self.source}: sampling = {self.sampling!r} has no prior")
        return load_prior(self.prior)

    @property
    def n_shards(self) -> int:
        return -(-self.members // self.shard_members)

    def shard_range(self, index: int) -> tuple[int, int]:
        """Members [start, stop) of shard `index`."""
        start = index * self.shard_members
        return start, min(start + self.shard_members, self.members)

    def base_set(self) -> ParameterSet:
        ps = resolve_base(self.base, f"{self.source}: base")
        return ps.replace(body=self.body, aero=self.aero)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop("source")
        d["axes"] = [{k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(a).items()}
                     for a in self.axes]
        d["map_axes"] = list(self.map_axes)
        d["map_bins"] = list(self.map_bins)
        return d

    @property
    def fingerprint(self) -> str:
        """sha256 of the canonical JSON of the resolved spec (what --resume compares).

        The [map] settings are left out: they change the pictures, not the members."""
        d = {k: v for k, v in self.to_dict().items() if k not in ("map_axes", "map_bins")}
        if not d["prior"]:
            d.pop("prior")  # specs without a prior keep the fingerprint they always had
        else:  # the prior's content, not only its name: an edited prior is another sweep
            from ..posterior.prior import prior_path

            d["prior_sha256"] = hashlib.sha256(prior_path(d["prior"]).read_bytes()).hexdigest()
        text = json.dumps(d, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    @classmethod
    def from_dict(cls, d: dict[str, Any], source: str = "") -> SweepSpec:
        """Inverse of `to_dict` (a resolved spec.json)."""
        d = dict(d)
        axes = tuple(Axis(**{k: (tuple(v) if isinstance(v, list) else v)
                             for k, v in a.items()}) for a in d.pop("axes"))
        d["map_axes"] = tuple(d.get("map_axes", ()))
        d["map_bins"] = tuple(d.get("map_bins", (24, 24)))
        return cls(**d, axes=axes, source=source)


def load_spec(path: str | Path) -> SweepSpec:
    """Read and validate a sweep spec TOML (module docstring); SpecError names file and field.

    A name that is no file but a spec shipped in the package (`default`) reads that spec."""
    from ..data import shipped_spec
    from ..io import read_toml

    if not Path(path).exists() and (shipped := shipped_spec(str(path))) is not None:
        path = shipped
    return spec_from_mapping(read_toml(path, SpecError), str(path))


def _num(doc: dict, key: str, where: str, default: Any, *, integer: bool = False,
         positive: bool = True) -> Any:
    v = doc.get(key, default)
    # Strict types: a boolean is no number, and an integer field takes no 2.0 (nor 2.7).
    if integer:
        ok = isinstance(v, int) and not isinstance(v, bool)
    else:
        ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
    if not ok:
        kind = "an integer" if integer else "a finite number"
        raise SpecError(f"{where}: {key} = {v!r} must be {kind}")
    if positive and v <= 0:
        raise SpecError(f"{where}: {key} = {v!r} must be > 0")
    return int(v) if integer else float(v)


def spec_from_mapping(doc: dict[str, Any], where: str = "spec") -> SweepSpec:
    """The validation of `load_spec` on an already parsed mapping."""
    unknown = set(doc) - TOP_KEYS
    if unknown:
        raise SpecError(f"{where}: unknown key {sorted(unknown)[0]!r} "
                        f"(allowed: {', '.join(sorted(TOP_KEYS))})")
    base_name = doc.get("base", "nominal")
    if not isinstance(base_name, str):
        raise SpecError(f"{where}: base = {base_name!r} must be a string")
    try:
        base = resolve_base(base_name, f"{where}: base")
    except ParameterError as exc:
        raise SpecError(str(exc)) from None
    body = doc.get("body", base.body)
    aero = doc.get("aero", base.aero)
    if body not in ("moving", "fixed"):
        raise SpecError(f"{where}: body = {body!r}; expected 'moving' or 'fixed'")
    if aero not in ("global", "segment"):
        raise SpecError(f"{where}: aero = {aero!r}; expected 'global' or 'segment'")
    duration = _num(doc, "duration_ms", where, 200.0)
    from ..run.simulate import DEFAULT_DT_MS, step_plan

    dt = _num(doc, "dt_ms", where, DEFAULT_DT_MS)
    fs = _num(doc, "fs_hz", where, 2000.0)
    tail = _num(doc, "tail_ms", where, min(100.0, duration / 2))

    try:
        n_samples, _, _ = step_plan(duration, dt, fs)
    except ParameterError as exc:
        raise SpecError(f"{where}: {exc}") from None
    if tail * fs / 1000.0 < 16 or tail * fs / 1000.0 > n_samples:
        raise SpecError(f"{where}: tail_ms = {tail:g} must hold at least 16 samples and at most "
                        f"the run ({n_samples} samples at {fs:g} Hz)")
    sampling = doc.get("sampling", "grid")
    if sampling not in SAMPLINGS:
        raise SpecError(f"{where}: sampling = {sampling!r}; expected one of {SAMPLINGS}")
    seed = _num(doc, "seed", where, 0, integer=True, positive=False)
    if seed < 0:
        raise SpecError(f"{where}: seed = {seed} must be >= 0")
    shard = _num(doc, "shard_members", where, 256, integer=True)
    if sampling == "prior" or "prior" in doc:
        return _prior_spec(doc, where, base_name, body, aero, duration, dt, fs, tail,
                           sampling, seed, shard)
    raw_axes = doc.get("axes")
    if not isinstance(raw_axes, list) or not raw_axes:
        raise SpecError(f"{where}: axes: give at least one [[axes]] table")
    axes = tuple(_axis(a, i, base, sampling, where) for i, a in enumerate(raw_axes))
    names = [a.name for a in axes]
    dup = {x for x in names if names.count(x) > 1}
    if dup:
        raise SpecError(f"{where}: axes: name {sorted(dup)[0]!r} used twice (give `name`)")
    if sampling == "grid":
        if "members" in doc:
            raise SpecError(f"{where}: members = {doc['members']!r} is for sobol/lhs; a grid has "
                            f"the product of its axis counts")
        members = math.prod(a.size for a in axes)  # Python ints: no overflow, no allocation
        what = (f"axes {' x '.join(a.name for a in axes)} = "
                f"{' x '.join(str(a.size) for a in axes)} grid values give")
    else:
        if "members" not in doc:
            raise SpecError(f"{where}: members: sampling = {sampling!r} needs a member count")
        members = _num(doc, "members", where, None, integer=True)
        what = "members ="
    if members > MAX_MEMBERS:
        raise SpecError(f"{where}: {what} {members} members, over the limit of {MAX_MEMBERS}; "
                        f"their member table alone would need "
                        f"{_size(members * _row_bytes(len(axes)))}")
    name = doc.get("name", Path(where).stem)
    if not isinstance(name, str) or not name:
        raise SpecError(f"{where}: name = {name!r} must be a non-empty string")
    map_axes, bins = _map_table(doc.get("map", {}), names, where)
    shard = min(shard, members)
    base = base.replace(body=body, aero=aero)
    _check_memory(base.n, n_samples, int(round(tail * fs / 1000.0)), shard, sampling, members,
                  len(axes), where)
    _check_bounds(base, axes, sampling, where)
    return SweepSpec(
        name=name, base=base_name, body=body, aero=aero,
        duration_ms=duration, dt_ms=dt, fs_hz=fs, tail_ms=tail, sampling=sampling,
        members=members, seed=seed, shard_members=shard, axes=axes,
        map_axes=map_axes, map_bins=bins, source=where)


def _prior_spec(doc: dict[str, Any], where: str, base_name: str, body: str, aero: str,
                duration: float, dt: float, fs: float, tail: float, sampling: str, seed: int,
                shard: int) -> SweepSpec:
    """The checks of a `sampling = "prior"` spec (module docstring)."""
    from ..posterior.prior import load_prior

    if sampling != "prior":
        raise SpecError(f"{where}: prior = {doc['prior']!r} needs sampling = 'prior'")
    if "axes" in doc:
        raise SpecError(f"{where}: axes: a prior sweep draws every parameter from its prior; "
                        f"remove the [[axes]] tables")
    name_p = doc.get("prior")
    if not isinstance(name_p, str) or not name_p:
        raise SpecError(f"{where}: prior = {name_p!r}: name a prior TOML (e.g. 'population')")
    if base_name != "nominal" or body != "moving" or aero != "global":
        raise SpecError(f"{where}: a prior sweep builds its members on the nominal set, body "
                        f"moving, aero global (Appendix A's reading); remove base/body/aero")
    prior = load_prior(name_p)
    cam = prior.camera
    if duration < cam.simulate_ms:
        raise SpecError(f"{where}: duration_ms = {duration:g} is shorter than the camera "
                        f"needs ({cam.simulate_ms:g} ms: the latest first frame at "
                        f"{cam.start_ms[1]:g} ms and {cam.frames} frames)")
    if fs != cam.frame_rate_hz:
        raise SpecError(f"{where}: fs_hz = {fs:g} must be the camera's frame rate "
                        f"({cam.frame_rate_hz:g} Hz, prior {prior.name})")
    if "members" not in doc:
        raise SpecError(f"{where}: members: sampling = 'prior' needs a member count")
    members = _num(doc, "members", where, None, integer=True)
    if members > MAX_MEMBERS:
        raise SpecError(f"{where}: members = {members}, over the limit of {MAX_MEMBERS}")
    name = doc.get("name", Path(where).stem)
    if not isinstance(name, str) or not name:
        raise SpecError(f"{where}: name = {name!r} must be a non-empty string")
    shard = min(shard, members)
    fine = int(round(duration * fs * cam.oversample / 1000.0))
    _check_memory(3, fine, int(round(tail * fs / 1000.0)), shard, sampling, members, 0, where)
    return SweepSpec(name=name, base="nominal", body="moving", aero="global",
                     duration_ms=duration, dt_ms=dt, fs_hz=fs, tail_ms=tail,
                     sampling="prior", members=members, seed=seed, shard_members=shard,
                     axes=(), prior=name_p, source=where)


def _row_bytes(n_axes: int) -> int:
    """Bytes of one member row in memory: 8 per numeric column, about 16 per short string."""
    return 8 * (n_axes + 15) + 3 * 16


def _size(n_bytes: float) -> str:
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if n_bytes >= scale:
            return f"{n_bytes / scale:.3g} {unit}"
    return f"{n_bytes / 1e3:.3g} kB"


# Peak float64 copies of the tail window the analysis makes (the finite copy, the window,
# the spectra) on top of the kernel's edges: an estimate, not a measurement.
ANALYSIS_COPIES = 4


def shard_bytes(n: int, n_samples: int, n_tail: int, shard_members: int) -> int:
    """Estimated peak memory of one shard (one kernel launch and its analysis): the edges
    (members x samples x 2n channels x 8 B) and the analysis' copies of the tail window."""
    return shard_members * 2 * n * 8 * (n_samples + ANALYSIS_COPIES * n_tail)


def _check_memory(n: int, n_samples: int, n_tail: int, shard: int, sampling: str,
                  members: int, n_axes: int, where: str) -> None:
    """Refuse, before anything is written, a shard or a design over the memory budget
    (simulate.DEFAULT_BUDGET_MB), naming the size it would need."""
    from ..run.simulate import DEFAULT_BUDGET_MB

    budget = DEFAULT_BUDGET_MB * 1e6
    need = shard_bytes(n, n_samples, n_tail, shard)
    if need > budget:
        one = shard_bytes(n, n_samples, n_tail, 1)
        fix = (f"at most {int(budget // one)} shard_members fit" if one <= budget else
               "shorten duration_ms or lower fs_hz")
        raise SpecError(f"{where}: one shard of {shard} members x {n_samples} samples x "
                        f"{2 * n} channels needs {_size(need)}, over the memory budget of "
                        f"{_size(budget)}; {fix}")
    if sampling == "lhs" and members * n_axes * 8 > budget:
        raise SpecError(f"{where}: sampling = 'lhs' holds its whole design of {members} members "
                        f"x {n_axes} axes ({_size(members * n_axes * 8)}), over the memory "
                        f"budget of {_size(budget)}; use sampling = 'sobol'")


def _axis(raw: Any, i: int, base: ParameterSet, sampling: str, where: str) -> Axis:
    w = f"{where}: axes[{i}]"
    if not isinstance(raw, dict):
        raise SpecError(f"{w}: expected a table, got {raw!r}")
    unknown = set(raw) - AXIS_KEYS
    if unknown:
        raise SpecError(f"{w}: unknown key {sorted(unknown)[0]!r} "
                        f"(allowed: {', '.join(sorted(AXIS_KEYS))})")
    key = raw.get("key")
    if not isinstance(key, str) or not key:
        raise SpecError(f"{w}: key = {key!r} must name a parameter, Q_R, Q_L, ap, ap_L or ap_R")
    w = f"{where}: axes[{i}] ({key})"
    fields: tuple[str, ...] = ()
    if key in Q_KEYS:
        mode = "q"
    elif key in AP_KEYS:
        mode = "ap"
        if base.n < 2:
            raise SpecError(f"{w}: an anterior/posterior gradient needs n >= 2 segments, "
                            f"base has n = {base.n}")
        raw_fields = raw.get("fields", ["m", "k"])
        if (not isinstance(raw_fields, list) or not raw_fields
                or not all(isinstance(f, str) and f in AP_FIELDS for f in raw_fields)):
            raise SpecError(f"{w}: fields = {raw_fields!r}; give a list from {list(AP_FIELDS)}")
        fields = tuple(raw_fields)
    else:
        try:
            parse_key(key, base.n, w)
        except ParameterError as exc:
            raise SpecError(str(exc)) from None
        mode = raw.get("mode", "factor")
        if mode not in ("factor", "absolute"):
            raise SpecError(f"{w}: mode = {mode!r}; expected 'factor' or 'absolute'")
    if "fields" in raw and mode != "ap":
        raise SpecError(f"{w}: fields is only for ap axes")
    spacing = raw.get("spacing", "linear")
    if spacing not in ("linear", "log"):
        raise SpecError(f"{w}: spacing = {spacing!r}; expected 'linear' or 'log'")
    values = raw.get("values")
    lo = hi = count = None
    if values is not None:
        if set(raw) & {"lo", "hi", "count"}:
            raise SpecError(f"{w}: give either values or lo/hi/count, not both")
        if not isinstance(values, list) or not values:
            raise SpecError(f"{w}: values = {values!r} is empty: give at least one value")
        if not all(isinstance(v, int | float) and not isinstance(v, bool)
                   and math.isfinite(v) for v in values):
            raise SpecError(f"{w}: values = {values!r} must be finite numbers")
        values = tuple(float(v) for v in values)
    else:
        for k in ("lo", "hi"):
            if k not in raw:
                raise SpecError(f"{w}: {k} missing (give lo, hi and count, or values)")
        lo = _num(raw, "lo", w, None, positive=False)
        hi = _num(raw, "hi", w, None, positive=False)
        if hi < lo:
            raise SpecError(f"{w}: hi = {hi:g} < lo = {lo:g}")
        if sampling == "grid":
            if "count" not in raw:
                raise SpecError(f"{w}: count missing (a grid axis needs count or values)")
            count = _num(raw, "count", w, None, integer=True, positive=False)
            if count < 0:
                raise SpecError(f"{w}: count = {count} must not be negative")
            if count == 0:
                raise SpecError(f"{w}: count = 0 gives an empty axis")
            if count > 1 and hi == lo:
                raise SpecError(f"{w}: lo = hi = {lo:g} with count = {count} repeats one value")
        elif "count" in raw:
            raise SpecError(f"{w}: count is for grids; sampling = {sampling!r} uses members")
        if spacing == "log" and lo <= 0:
            raise SpecError(f"{w}: spacing = 'log' needs lo > 0, got lo = {lo:g}")
    name = raw.get("name", key)
    if not isinstance(name, str) or not name:
        raise SpecError(f"{w}: name = {name!r} must be a non-empty string")
    return Axis(key=key, name=name, mode=mode, lo=lo, hi=hi, count=count, values=values,
                spacing=spacing, fields=fields)


def _map_table(raw: Any, names: list[str], where: str) -> tuple[tuple[str, ...], tuple[int, int]]:
    if not isinstance(raw, dict):
        raise SpecError(f"{where}: map must be a table")
    unknown = set(raw) - MAP_KEYS
    if unknown:
        raise SpecError(f"{where}: map: unknown key {sorted(unknown)[0]!r}")
    axes = raw.get("axes", names[:2])
    if not isinstance(axes, list) or not all(isinstance(a, str) for a in axes):
        raise SpecError(f"{where}: map.axes = {axes!r} must be a list of axis names")
    axes = tuple(axes)
    for a in axes:
        if a not in names:
            raise SpecError(f"{where}: map.axes: {a!r} is not a sweep axis ({', '.join(names)})")
    if len(axes) > 2:
        raise SpecError(f"{where}: map.axes = {list(axes)!r}: at most two axes")
    bins = raw.get("bins", [24, 24])
    if (not isinstance(bins, list) or len(bins) != 2
            or not all(isinstance(b, int) and not isinstance(b, bool) and 2 <= b <= 1000
                       for b in bins)):
        raise SpecError(f"{where}: map.bins = {bins!r} must be two integers in 2..1000")
    return axes, (int(bins[0]), int(bins[1]))


def _check_bounds(base: ParameterSet, axes: tuple[Axis, ...], sampling: str,
                  where: str) -> None:
    """Each axis alone at its extreme values must give a valid set (e.g. masses > 0)."""
    for axis in axes:
        ext = axis.extremes(sampling)
        if axis.mode in ("q", "ap") and np.any(ext <= 0):
            raise SpecError(f"{where}: axes {axis.name}: value {ext.min():g} must be > 0 "
                            f"(a {'frequency scaling Q' if axis.mode == 'q' else 'gradient'})")
        if axis.mode in ("q", "ap") and (ext[0] < SCALE_RANGE[0] or ext[1] > SCALE_RANGE[1]):
            what = ("a frequency scaling Q (eq. 2.18)" if axis.mode == "q" else
                    "a dorsal/ventral gradient")
            raise SpecError(f"{where}: axes {axis.name} = {_fmt(ext)} leaves the allowed "
                            f"{SCALE_RANGE[0]:g}..{SCALE_RANGE[1]:g} of {what}")
        values = {k: np.broadcast_to(np.asarray(getattr(base, k), dtype=np.float64),
                                     (2,) + np.shape(getattr(base, k))).copy()
                  for k in FIELD_NAMES}
        apply_axes(values, (axis,), ext[:, None], base.n)
        try:
            validate_values(values, base.n, "")
        except ParameterError as exc:
            msg = str(exc).split(": ", 1)[-1]
            raise SpecError(f"{where}: axes {axis.name} = {_fmt(ext)} makes {msg}") from None


def _fmt(ext: np.ndarray) -> str:
    return f"[{ext[0]:g}, {ext[1]:g}]"


__all__ = ["AP_FIELDS", "FIELDS", "SAMPLINGS", "Axis", "SweepSpec", "load_spec",
           "spec_from_mapping"]
