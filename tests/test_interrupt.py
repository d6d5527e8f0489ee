"""Ctrl-C acts promptly on a long simulation: kernel launches are sliced in bounded time."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np

from vfensemble.kernels import run_chunk
from vfensemble.model.params import nominal
from vfensemble.run.simulate import initial_state, simulate


def _threads(pid: int) -> int:
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("Threads:"):
                return int(line.split()[1])
    return 0


def test_sigint_stops_a_long_simulate_within_seconds(tmp_path):
    # 2000 s of simulated time: hours of kernel time, far beyond the test
    cmd = [sys.executable, "-m", "vfensemble", "simulate", "--duration", "2000000",
           "--fs", "10", "--threads", "2", "--out", str(tmp_path / "out")]
    env = {**os.environ, "COLUMNS": "120"}
    # A short run of the same command first, so the kernel is in Taichi's offline cache: on
    # a cold cache the long run would be interrupted while compiling, which Taichi finishes
    # before it lets Ctrl-C through (a compile, not a simulation, would be timed).
    warm = cmd[:5] + ["2000"] + cmd[6:-1] + [str(tmp_path / "warm")]
    subprocess.run(warm, capture_output=True, env=env, timeout=600, check=True)
    # Ctrl-C as at a terminal: the child's SIGINT at its default (pytest-xdist's workers, like
    # a shell's background jobs, ignore it, and a child inherits that).
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        # Taichi's thread pool appears with ti.init; the kernel (cached) runs right after
        t0 = time.monotonic()
        while _threads(proc.pid) < 3 and proc.poll() is None and time.monotonic() - t0 < 120:
            time.sleep(0.1)
        time.sleep(3.0)
        assert proc.poll() is None, proc.communicate()
        sent = time.monotonic()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
        waited = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert waited < 5.0, waited  # ~0.25 s expected; generous on a shared machine
    lines = [x for x in err.strip().splitlines() if not x.startswith("[Taichi]")]
    # a run this long says how long it would take (once, when it starts), then stops
    if lines and lines[0].startswith("warning: integrating 1 member(s)"):
        lines = lines[1:]
    assert lines == ["interrupted"], err
    assert out == ""
    assert not (tmp_path / "out").exists()


def test_sliced_launches_equal_one_launch(monkeypatch):
    """The slice boundaries (any step count) do not change a single bit."""
    import vfensemble.kernels as kernels

    ps = nominal()
    sets = [ps, ps.replace(Ps=0.012), ps.scaled(m=1.1)]
    whole = simulate(sets, duration_ms=12.0, states=True, aero=True)
    monkeypatch.setattr(kernels, "SLICE_S", 1e-9)  # every launch one step after the first
    monkeypatch.setattr(kernels, "FIRST_SLICE_STEPS", 7)
    sliced = simulate(sets, duration_ms=12.0, states=True, aero=True)
    for name in ("edges", "states", "aero", "final_state"):
        np.testing.assert_array_equal(getattr(whole, name), getattr(sliced, name))


def test_divergence_across_slices_is_flagged_once(monkeypatch):
    import vfensemble.kernels as kernels

    bad = nominal().replace(m=np.full((2, 2, 3), 1e-6), k=np.full((2, 2, 3), 1e-6),
                            kappa=np.zeros((2, 2, 4)), kappa_s=np.zeros((2, 3)), Ps=50.0)
    from vfensemble.model.ensemble import Ensemble

    ens = Ensemble.from_sets([nominal(), bad])
    y0 = initial_state(ens)
    args = (ens.values, 3, "moving", "global", y0, 2000, 50, 0.01, 41)
    one = run_chunk(*args)
    monkeypatch.setattr(kernels, "SLICE_S", 1e-9)
    monkeypatch.setattr(kernels, "FIRST_SLICE_STEPS", 3)
    many = run_chunk(*args)
    assert one.diverged_step[0] == -1 and one.diverged_step[1] > 0
    np.testing.assert_array_equal(one.diverged_step, many.diverged_step)
    np.testing.assert_array_equal(one.edges, many.edges)
    np.testing.assert_array_equal(one.final_state, many.final_state)
    first = -(-int(one.diverged_step[1]) // 50)
    assert np.isnan(one.edges[1, first:]).all() and np.isfinite(one.edges[1, :first]).all()
