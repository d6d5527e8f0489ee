"""Taichi initialisation: once per process, quiet, CPU float64 by default (STYLE.md)."""

from __future__ import annotations

import contextlib
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import SpecError
from .target import configure as configure_target

os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "0")
os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")

ARCHES = ("cpu", "cuda")
PRECISIONS = ("f64", "f32")


def cache_dir() -> Path:
    """The user's cache folder for vfensemble: $VFENSEMBLE_CACHE, else
    $XDG_CACHE_HOME/vfensemble, else ~/.cache/vfensemble; a per-user temporary folder
    where that one cannot be written. Taichi's compiled kernels go to its `taichi`
    subfolder, so that they persist across runs."""
    if os.environ.get("VFENSEMBLE_CACHE"):
        path = Path(os.environ["VFENSEMBLE_CACHE"])
    else:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"),
                                                               ".cache")
        path = Path(base) / "vfensemble"
    try:
        path.mkdir(parents=True, exist_ok=True)
        if os.access(path, os.W_OK):
            return path
    except OSError:
        pass
    import tempfile

    path = Path(tempfile.gettempdir()) / f"vfensemble-{os.getuid()}"
    path.mkdir(exist_ok=True)
    return path


def drop_stale_cache_locks(folder: Path, max_age_s: float = 60.0) -> list[Path]:
    """Remove lock files older than `max_age_s` under Taichi's cache `folder`.

    Taichi holds `ticache.lock` only while it reads or writes the cache's index (well under a
    second); a process killed meanwhile (SIGKILL, a Ctrl-C during the dump) leaves it behind,
    and every later start then waits on it for tens of seconds and prints Taichi's warnings
    on stderr. A lock older than a minute has no living owner."""
    now = time.time()
    dropped = []
    for lock in folder.glob("**/*.lock"):
        try:
            if now - lock.stat().st_mtime > max_age_s:
                lock.unlink()
                dropped.append(lock)
        except OSError:
            pass  # another process took or removed it meanwhile
    return dropped


_state: dict[str, Any] = {}


@contextlib.contextmanager
def _quiet_stdout():
    """`ti.init` prints `[Taichi] Starting on arch=...` on fd 1 (C++ logger): drop it, so that
    stdout stays clean for pipes and stderr holds only the project's own lines."""
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.close(devnull)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def init(arch: str = "cpu", threads: int | None = None, fast_math: bool = True,
         precision: str | None = None) -> Any:
    """Initialise Taichi once; later calls must ask for the same backend.

    `arch` is "cpu" (default, x64) or "cuda" (only when named: probing GPU backends on a
    machine without one can crash the process). `precision` is the kernels' floating-point
    type, "f64" (default) or "f32" (twice the lanes per vector; its accuracy against f64 in
    docs/performance.md): Taichi's literals take the process's default type, so it is one
    choice per process; None keeps the one already made (else f64). Calling `ti.init` twice
    would invalidate every compiled kernel, so a second, different request is an error.
    """
    if precision is not None and precision not in PRECISIONS:
        raise SpecError(f"precision: expected one of {', '.join(PRECISIONS)}, got {precision!r}")
    if "config" in _state:
        have = _state["config"]
        if ((threads is not None or arch != have[0]) and (arch, threads, fast_math) != have[:3]
                or precision not in (None, have[3])):
            raise RuntimeError(
                f"Taichi already initialised with arch={have[0]!r}, threads={have[1]}, "
                f"fast_math={have[2]}, precision={have[3]}; cannot switch to "
                f"{(arch, threads, fast_math, precision)} in the same process")
        return _state["ti"]
    precision = precision or "f64"
    want = (arch, threads, fast_math, precision)
    if arch not in ARCHES:
        raise ValueError(f"arch: expected one of {ARCHES}, got {arch!r}")
    if arch == "cuda":
        _probe_cuda()
    with _quiet_stdout():
        import taichi as ti

        # before ti.init: Taichi's LLVM reads the host CPU's name when it starts
        cpu = configure_target().cache_name if arch == "cpu" else "default"
        # kernels compiled for one target are not reused under another (the offline cache
        # holds the optimized, vectorized IR, with or without `contract` on its arithmetic)
        folder = cache_dir() / "taichi" / (cpu + ("-f32" if precision == "f32" else ""))
        drop_stale_cache_locks(folder)
        kwargs: dict[str, Any] = dict(default_fp=ti.f32 if precision == "f32" else ti.f64,
                                      fast_math=fast_math,
                                      log_level=ti.WARN, offline_cache=True,
                                      offline_cache_file_path=str(folder),
                                      # the state vector is unrolled on purpose (S = 4(2n+1))
                                      unrolling_limit=0,
                                      # Taichi's control-flow-graph passes (store forwarding,
                                      # dead stores) took 3/4 of the lanes kernel's compile
                                      # (62 s against 15 s) for no speed: LLVM does the same
                                      # on the IR (docs/performance.md, compile time)
                                      cfg_optimization=False)
        if threads:
            kwargs["cpu_max_num_threads"] = int(threads)
        ti.init(arch=ti.cpu if arch == "cpu" else ti.cuda, **kwargs)
    _state["config"] = want
    _state["ti"] = ti
    return ti


def precision() -> str:
    """The kernels' floating-point type in this process ("f64" before `init`)."""
    return _state["config"][3] if "config" in _state else "f64"


def real() -> Any:
    """The Taichi type of the kernels' floats (after `init`)."""
    ti = _state["ti"]
    return ti.f32 if precision() == "f32" else ti.f64


def np_real() -> type:
    """The numpy type of the kernels' floats: arrays passed to a kernel must have it."""
    return np.float32 if precision() == "f32" else np.float64


_PROBE = """
import os, taichi as ti
os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")
ti.init(arch=ti.cuda, log_level=ti.ERROR)
print(ti.lang.impl.current_cfg().arch.name)
"""


def _probe_cuda() -> None:
    """Try CUDA in a child process first: a broken GPU stack can crash the process, and
    Taichi silently falls back to the CPU when CUDA is missing."""
    import subprocess

    from ..errors import VfError

    try:
        out = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True,
                             timeout=120, env={**os.environ, "ENABLE_TAICHI_HEADER_PRINT": "0"})
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise VfError(f"--arch cuda: probing CUDA failed ({exc})") from None
    arch = out.stdout.strip().splitlines()[-1] if out.stdout.strip() else ""
    if out.returncode != 0 or arch != "cuda":
        raise VfError(f"--arch cuda: no usable CUDA device here (Taichi reports "
                      f"{arch or 'exit code ' + str(out.returncode)}); use --arch cpu")


def initialized() -> tuple[str, int | None, bool] | None:
    return _state.get("config")
