"""The kernel against the C yardsticks (`vf_ens.c`, `vf_ens_simd.c`), side by side in one run.

The yardstick (a folder holding `vf_ens.c`, `nominal.json` and `run_yardstick.py`) is classic
RK4 in C, one member per loop iteration, OpenMP over members, gcc -O3 -march=native. Its
members: the nominal seven-mass set (n = 3, body moving, aero global, c = 3 × nominal k) with
the 12 cover masses and 12 body-cover stiffnesses of member j multiplied by row j of
`numpy.random.default_rng(2012).uniform(0.8, 1.2, (N, 24))`, every damping coefficient b at
its nominal value (the kernel's members get the ζ that give that b), from the state `s0`,
280 ms at dt 0.01 ms (28 000 steps), the six edges every 50 steps (561 samples).

`vf_ens_simd.c` (optional in the folder) is the same equations hand-vectorized: members in
blocks of 16 lanes stored structure-of-arrays, every branch a select, one `#pragma omp simd`
loop over the lanes per right-hand side, same flags; its output equals vf_ens.c's.

`compare()` builds the C libraries into a user cache folder (never into the yardstick folder),
checks that the integrators agree on the first members over the first 50 ms, then times the
kernel (its default form, members in SIMD lanes), its one-member-per-iteration form
("scalar"), that form's shared-constants variant and the C codes interleaved, `repeats`
times, and reports medians of the per-repeat ratios, with the CPU and the LLVM target the
kernel was compiled for (`kernels.target`).
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import shutil
import subprocess
import tempfile
import time
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import SpecError
from ..kernels.backend import cache_dir
from ..model.ensemble import Ensemble
from ..model.params import nominal

DT_MS, STRIDE, N_STEPS = 0.01, 50, 28000
CFLAGS = ("-O3", "-march=native", "-fopenmp", "-fPIC", "-shared")
AGREE_MEMBERS, AGREE_MS, AGREE_CM = 8, 50.0, 1e-12
WARMUP_MEMBERS = 2
# the kernel's forms the bench times (`kernels.build`): the default (SIMD lanes), one member
# per loop iteration, and that with shared constants (the cost of per-member generality)
FORMS: dict[str, dict[str, Any]] = {"kernel": {}, "scalar": {"lanes": 0},
                                    "shared": {"lanes": 0, "shared": True}}
_FIELDS = (("c", 12), ("d", 12), ("bo", 12), ("bc", 12), ("kap", 16), ("ks", 6), ("L", 3),
           ("w", 3), ("mB", 2), ("kB", 2), ("bB", 2))


class _Shared(ctypes.Structure):
    _fields_ = [(name, ctypes.c_double * size) for name, size in _FIELDS] + [
        ("Ps", ctypes.c_double)]


def check_folder(folder: Path) -> dict[str, Any]:
    """The folder's nominal.json, after checking that vf_ens.c is there too."""
    src = Path(folder) / "vf_ens.c"
    if not src.is_file():
        raise SpecError(f"--yardstick: {src}: no such file")
    return read_nominal(folder)


def read_nominal(folder: Path) -> dict[str, Any]:
    path = Path(folder) / "nominal.json"
    try:
        nom = json.loads(path.read_text())
    except FileNotFoundError:
        raise SpecError(f"--yardstick: {path}: no such file") from None
    except (OSError, ValueError) as exc:
        raise SpecError(f"--yardstick: {path}: not readable JSON ({exc})") from None
    sizes = dict(_FIELDS, m=12, k=12, s0=28)
    for key, size in sizes.items():
        if not isinstance(nom, dict) or np.shape(nom.get(key)) != (size,):
            raise SpecError(f"--yardstick: {path}: field {key!r} must hold {size} numbers")
    if not isinstance(nom.get("Ps"), (int, float)) or isinstance(nom["Ps"], bool):
        raise SpecError(f"--yardstick: {path}: field 'Ps' must be a number")
    return nom


# the C implementations: source file and entry point (the same signature)
IMPLS = {"c": ("vf_ens.c", "vf_ensemble"), "simd": ("vf_ens_simd.c", "vf_ensemble_simd")}


def cpu_name(cpuinfo: str = "/proc/cpuinfo") -> str:
    """The processor's model name with its family and model numbers, as /proc/cpuinfo gives
    them (a virtual machine may name only the vendor: "AMD EPYC (family 26, model 2)"),
    else the platform's word."""
    import platform

    fields: dict[str, str] = {}
    try:
        with open(cpuinfo) as fh:
            for line in fh:
                key, _, value = line.partition(":")
                key = key.strip()
                if key in ("model name", "cpu family", "model") and key not in fields:
                    fields[key] = value.strip()
                if not line.strip() and fields:
                    break
    except OSError:
        pass
    if "model name" not in fields:
        return platform.processor() or platform.machine()
    extra = ", ".join(f"{k.replace('cpu ', '')} {fields[k]}" for k in ("cpu family", "model")
                      if k in fields)
    return f"{fields['model name']} ({extra})" if extra else fields["model name"]


def machine() -> dict[str, Any]:
    """CPU, its x86-64 level and the LLVM target of this process's kernels (for result files)."""
    from ..kernels.target import current

    t = current()
    return {"cpu": cpu_name(), "cpus": os.cpu_count(),
            "llvm_host_name": t.llvm_name if t else "", "llvm_target": t.name if t else "",
            "x86_64_level": t.level if t else "", "vector_bits": t.vector_bits if t else 0,
            "fma": bool(t and t.contract)}


def build_library(folder: Path, impl: str = "c") -> Path | None:
    """Compile `folder/vf_ens.c` (impl "c") or `vf_ens_simd.c` ("simd") with gcc into the
    cache (by source hash); None without gcc."""
    src = Path(folder) / IMPLS[impl][0]
    if not src.is_file():
        raise SpecError(f"--yardstick: {src}: no such file")
    gcc = shutil.which("gcc")
    if gcc is None:
        return None
    code = src.read_bytes()
    tag = hashlib.sha256(code + " ".join(CFLAGS).encode()).hexdigest()[:16]
    out = cache_dir() / "yardstick" / f"{src.stem}-{tag}.so"
    if out.is_file():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=out.parent)
    os.close(fd)
    try:
        subprocess.run([gcc, *CFLAGS, "-o", tmp, str(src), "-lm"], check=True,
                       capture_output=True, text=True)
        os.replace(tmp, out)
    except subprocess.CalledProcessError as exc:
        raise SpecError(f"--yardstick: gcc failed on {src}: "
                        f"{exc.stderr.strip().splitlines()[-1] if exc.stderr else exc}") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out


def members(n_members: int, nom: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """(m, k), each (N, 12) in the order fold, layer, segment: the yardstick's members."""
    f = np.random.default_rng(2012).uniform(0.8, 1.2, (n_members, 24))
    return np.asarray(nom["m"])[None] * f[:, :12], np.asarray(nom["k"])[None] * f[:, 12:]


def kernel_ensemble(m: np.ndarray, k: np.ndarray, nom: dict[str, Any]) -> Ensemble:
    """The yardstick's members as an Ensemble: b kept at nominal while m and k vary."""
    N = m.shape[0]
    shape = (N, 2, 2, 3)
    m4, k4 = m.reshape(shape), k.reshape(shape)
    root = 2.0 * np.sqrt(m4 * k4)
    mb, kb = np.asarray(nom["mB"]), np.asarray(nom["kB"])
    fields = dict(
        m=m4, k=k4, c=np.asarray(nom["c"]).reshape(2, 2, 3),
        d=np.asarray(nom["d"]).reshape(2, 2, 3),
        zeta_open=np.asarray(nom["bo"]).reshape(2, 2, 3) / root,
        zeta_closed=np.asarray(nom["bc"]).reshape(2, 2, 3) / root,
        kappa=np.asarray(nom["kap"]).reshape(2, 2, 4),
        kappa_s=np.asarray(nom["ks"]).reshape(2, 3), L=np.asarray(nom["L"]),
        w=np.asarray(nom["w"]), m_body=mb, k_body=kb,
        zeta_body=np.asarray(nom["bB"]) / (2.0 * np.sqrt(mb * kb)), Ps=nom["Ps"])
    return Ensemble.from_arrays(3, "moving", "global", base=nominal(), size=N, **fields)


def run_c(lib_path: Path, m: np.ndarray, k: np.ndarray, nom: dict[str, Any], n_steps: int,
          threads: int, impl: str = "c") -> tuple[np.ndarray, float]:
    """A C yardstick on members (m, k): edges (N, n_steps/STRIDE + 1, 6) and seconds."""
    lib = ctypes.CDLL(str(lib_path))
    dp = ctypes.POINTER(ctypes.c_double)
    entry = getattr(lib, IMPLS[impl][1])
    entry.argtypes = [ctypes.c_int, dp, dp, ctypes.POINTER(_Shared), dp,
                      ctypes.c_double, ctypes.c_int, ctypes.c_int, dp, ctypes.c_int]
    shared = _Shared()
    for name, _ in _FIELDS:
        getattr(shared, name)[:] = [float(v) for v in nom[name]]
    shared.Ps = float(nom["Ps"])
    m, k = np.ascontiguousarray(m), np.ascontiguousarray(k)
    s0 = np.ascontiguousarray(nom["s0"], dtype=np.float64)
    out = np.empty((m.shape[0], n_steps // STRIDE + 1, 6))
    t0 = time.perf_counter()
    entry(m.shape[0], m.ctypes.data_as(dp), k.ctypes.data_as(dp), ctypes.byref(shared),
          s0.ctypes.data_as(dp), DT_MS, n_steps, STRIDE, out.ctypes.data_as(dp), int(threads))
    return out, time.perf_counter() - t0


def run_kernel(ens: Ensemble, nom: dict[str, Any], n_steps: int,
               **form: Any) -> tuple[np.ndarray, float]:
    """The Taichi kernel (in `form`, see FORMS) on the same members: edges
    (N, n_steps/STRIDE + 1, 6) and seconds."""
    from ..kernels import run_chunk

    y0 = np.tile(np.asarray(nom["s0"], dtype=np.float64), (len(ens), 1))
    t0 = time.perf_counter()
    out = run_chunk(ens.values, 3, "moving", "global", y0, n_steps, STRIDE, DT_MS,
                    n_steps // STRIDE + 1, **form)
    return out.edges, time.perf_counter() - t0


def libraries(folder: Path) -> dict[str, Path]:
    """The C implementations found in `folder`, compiled: {"c": path[, "simd": path]}; empty
    without gcc. vf_ens.c is required, vf_ens_simd.c optional."""
    libs = {}
    for impl, (src, _) in IMPLS.items():
        if impl == "c" or (Path(folder) / src).is_file():
            path = build_library(folder, impl)
            if path is not None:
                libs[impl] = path
    return libs


def agreement(libs: dict[str, Path], nom: dict[str, Any], threads: int) -> dict[str, Any]:
    """Largest edge difference (cm) between the kernel and each C code on the first
    AGREE_MEMBERS over the first AGREE_MS."""
    m, k = members(AGREE_MEMBERS, nom)
    steps = int(round(AGREE_MS / DT_MS))
    ours, _ = run_kernel(kernel_ensemble(m, k, nom), nom, steps)
    res: dict[str, Any] = {"members": AGREE_MEMBERS, "ms": AGREE_MS, "tolerance_cm": AGREE_CM}
    for impl, path in libs.items():
        theirs, _ = run_c(path, m, k, nom, steps, threads, impl)
        key = "max_edge_diff_cm" if impl == "c" else f"max_edge_diff_{impl}_cm"
        res[key] = float(np.abs(ours - theirs).max())
    if libs:
        res["agree"] = bool(max(v for key, v in res.items() if key.startswith("max_edge"))
                            <= AGREE_CM)
    return res


def compare(folder: Path, sizes: tuple[int, ...] = (1000, 10000), repeats: int = 3,
            threads: int | None = None, n_steps: int = N_STEPS) -> dict[str, Any]:
    """Agreement, then interleaved timings: kernel, scalar and shared-constants kernel, the
    C codes; medians of the per-repeat ratios."""
    folder = Path(folder)
    nom = check_folder(folder)
    libs = libraries(folder)
    threads = threads or os.cpu_count() or 1
    res: dict[str, Any] = {
        "yardstick": str(folder), "gcc": bool(libs), "simd": "simd" in libs,
        "threads": threads, "dt_ms": DT_MS, "steps": n_steps, "repeats": repeats,
        "machine": machine(), "agreement": agreement(libs, nom, threads), "sizes": [],
        "load_average": {"start": os.getloadavg()[0]}}
    if res["agreement"].get("agree") is False:
        worst = max((v, key) for key, v in res["agreement"].items()
                    if key.startswith("max_edge"))
        name = "vf_ens_simd.c" if "simd" in worst[1] else "vf_ens.c"
        raise SpecError(f"--yardstick: the kernel and {folder}/{name} disagree by "
                        f"{worst[0]:.3g} cm over the first {AGREE_MS:g} ms "
                        f"(tolerance {AGREE_CM:g} cm)")
    m, k = members(WARMUP_MEMBERS, nom)
    for form in FORMS.values():  # compile outside the timings
        run_kernel(kernel_ensemble(m, k, nom), nom, 2, **form)
    for N in sizes:
        m, k = members(N, nom)
        ens = kernel_ensemble(m, k, nom)
        rows = []
        for _ in range(repeats):
            row: dict[str, float] = {}
            for name, form in FORMS.items():
                row |= _timed(name, partial(run_kernel, ens, nom, n_steps, **form))
            for impl, path in libs.items():
                row |= _timed(impl, partial(run_c, path, m, k, nom, n_steps, threads, impl))
            rows.append(row)
        entry: dict[str, Any] = {"n_members": N, "runs": rows}
        for key in (k for k in rows[0] if not k.endswith("_cpu_s")):
            med = float(np.median([r[key] for r in rows]))
            entry[key.replace("_s", "_member_steps_per_s")] = N * n_steps / med
        pairs = [("kernel", "scalar"), ("shared", "scalar")]
        for impl in libs:
            pairs += [(name, impl) for name in FORMS]
        for fast, base in pairs:  # > 1: `fast` is faster
            for clock in ("", "_cpu"):
                ratios = [r[f"{base}{clock}_s"] / r[f"{fast}{clock}_s"] for r in rows]
                entry[f"{fast}_over_{base}{clock}"] = float(np.median(ratios))
                entry[f"{fast}_over_{base}{clock}_range"] = [float(min(ratios)),
                                                             float(max(ratios))]
        res["sizes"].append(entry)
    res["load_average"]["end"] = os.getloadavg()[0]  # 1-minute averages: the cores are shared
    return res


def _timed(name: str, run: Any) -> dict[str, float]:
    """Wall seconds of `run()` (its own clock) and the CPU seconds this process spent in it
    (all threads): on a shared machine the CPU time leaves out the time a thread waited
    for a core, so its ratios move less with the neighbours' load than the wall clock's."""
    c0 = time.process_time()
    seconds = run()[1]
    return {f"{name}_s": seconds, f"{name}_cpu_s": time.process_time() - c0}


def format_compare(res: dict[str, Any]) -> str:
    a = res["agreement"]
    mach = res.get("machine", {})
    lines = [f"yardstick {res['yardstick']}: {res['steps']} RK4 steps at dt {res['dt_ms']:g} "
             f"ms, {res['threads']} threads, {res['repeats']} interleaved repeats (medians), "
             f"load average {res['load_average']['start']:.1f} at the start, "
             f"{res['load_average']['end']:.1f} at the end",
             f"cpu {mach.get('cpu', '?')}: kernels compiled for LLVM target "
             f"{mach.get('llvm_target') or '?'} (LLVM's own name of this CPU: "
             f"{mach.get('llvm_host_name') or '?'}), {mach.get('vector_bits', 0)}-bit vectors"
             f"{', fused multiply-add' if mach.get('fma') else ', no FMA'}"]
    if not res["gcc"]:
        lines.append("gcc not found: the C yardstick was not built; the kernel alone")
    else:
        lines.append(f"agreement: edges within {a['max_edge_diff_cm']:.2g} cm of the C code "
                     f"on the first {a['members']} members over {a['ms']:g} ms "
                     f"(tolerance {a['tolerance_cm']:g})")
    nan = float("nan")
    cols = [("kernel", "kernel"), ("scalar", "scalar"), ("shared", "shared"), ("c", "C"),
            ("simd", "SIMD C")]
    lines.append(f"{'members':>8} " + " ".join(f"{label + ' M/s':>11}" for _, label in cols)
                 + f" {'kernel/C':>9} {'kernel/SIMD':>12} {'scalar/C':>9} {'shared/C':>9}"
                 f" {'kernel/scalar':>14}")
    for e in res["sizes"]:
        rates = [e.get(f"{name}_member_steps_per_s", nan) / 1e6 for name, _ in cols]
        ratios = [e.get(key, nan) for key in ("kernel_over_c", "kernel_over_simd",
                                              "scalar_over_c", "shared_over_c")]
        lines.append(f"{e['n_members']:>8} " + " ".join(f"{r:>11.2f}" for r in rates)
                     + f" {ratios[0]:>9.2f} {ratios[1]:>12.2f} {ratios[2]:>9.2f}"
                     f" {ratios[3]:>9.2f} {e['kernel_over_scalar']:>14.2f}")
    for e in res["sizes"]:
        if "kernel_over_simd_cpu" in e:
            lines.append(f"{e['n_members']:>8} by CPU time: kernel/C "
                         f"{e['kernel_over_c_cpu']:.2f}, kernel/SIMD "
                         f"{e['kernel_over_simd_cpu']:.2f}")
    lines.append("(member-steps per second; ratios > 1: the first is faster; kernel: members "
                 "in SIMD lanes, scalar: one member per iteration, shared: scalar with "
                 "shared constants; C: vf_ens.c, SIMD C: vf_ens_simd.c; by CPU time: the "
                 "same ratios of this process's CPU seconds, less sensitive to other load)")
    return "\n".join(lines)
