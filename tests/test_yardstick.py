"""The kernel against the plain C yardstick: same members, agreement, the bench's report."""

from __future__ import annotations

import importlib.util
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from vfensemble.cli import app
from vfensemble.run import yardstick as ys

ROOT = Path(__file__).resolve().parent.parent
CANDIDATES = [Path(os.environ["VFENSEMBLE_YARDSTICK"])] if os.environ.get(
    "VFENSEMBLE_YARDSTICK") else [ROOT.parent / "shared" / "yardstick",
                                  ROOT.parent.parent / "shared" / "yardstick"]
FOLDER = next((p for p in CANDIDATES if (p / "vf_ens.c").is_file()), None)
needs_folder = pytest.mark.skipif(FOLDER is None, reason="no yardstick folder (vf_ens.c)")
needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="no gcc")


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("VFENSEMBLE_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


@needs_folder
def test_members_are_the_yardstick_scripts_members():
    spec = importlib.util.spec_from_file_location("run_yardstick", FOLDER / "run_yardstick.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    nom = ys.read_nominal(FOLDER)
    for a, b in zip(ys.members(5, nom), mod.members(5, nom), strict=True):
        np.testing.assert_array_equal(a, b)


@needs_folder
def test_kernel_members_keep_b_at_nominal():
    nom = ys.read_nominal(FOLDER)
    m, k = ys.members(4, nom)
    ens = ys.kernel_ensemble(m, k, nom)
    from vfensemble.kernels import columns, constants

    c, col = constants(ens.values, 3), columns(3)
    np.testing.assert_allclose(c[:, col["b_open"]:col["b_open"] + 12],
                               np.tile(nom["bo"], (4, 1)), rtol=1e-15)
    np.testing.assert_allclose(c[:, col["b_body"]:col["b_body"] + 2],
                               np.tile(nom["bB"], (4, 1)), rtol=1e-15)
    np.testing.assert_allclose(1.0 / c[:, col["inv_m"]:col["inv_m"] + 12], m, rtol=1e-15)


@needs_folder
@needs_gcc
def test_kernel_agrees_with_the_c_codes_over_50_ms(cache):
    libs = ys.libraries(FOLDER)
    assert set(libs) == {"c", "simd"} and all(cache in p.parents for p in libs.values())
    res = ys.agreement(libs, ys.read_nominal(FOLDER), threads=2)
    assert res["agree"] and res["max_edge_diff_cm"] <= 1e-12, res
    assert res["max_edge_diff_simd_cm"] <= 1e-12, res


@needs_folder
def test_without_gcc_the_kernel_is_reported_alone(cache, monkeypatch):
    monkeypatch.setattr(ys.shutil, "which", lambda name: None)
    res = ys.compare(FOLDER, sizes=(9,), repeats=1, n_steps=100)
    assert res["gcc"] is False and "max_edge_diff_cm" not in res["agreement"]
    (entry,) = res["sizes"]
    assert "c_s" not in entry["runs"][0] and entry["kernel_member_steps_per_s"] > 0
    assert "gcc not found" in ys.format_compare(res)


@needs_folder
@needs_gcc
def test_compare_reports_ratios(cache):
    res = ys.compare(FOLDER, sizes=(16,), repeats=2, n_steps=200)
    (entry,) = res["sizes"]
    assert len(entry["runs"]) == 2
    for key in ("kernel_over_c", "scalar_over_c", "shared_over_c", "kernel_over_scalar",
                "shared_over_scalar", "kernel_over_simd", "scalar_over_simd"):
        assert np.isfinite(entry[key]) and entry[key] > 0
        low, high = entry[key + "_range"]
        assert low <= entry[key] <= high
    text = ys.format_compare(res)
    assert "kernel/C" in text and "kernel/SIMD" in text
    assert f"LLVM target {res['machine']['llvm_target']}" in text
    assert res["machine"]["cpu"] and res["machine"]["cpus"] >= 1


def test_bench_refuses_a_missing_yardstick_folder(tmp_path):
    result = CliRunner().invoke(app, ["bench", "--yardstick", str(tmp_path / "none")],
                                env={"COLUMNS": "120"})
    assert result.exit_code == 2
    assert result.stderr.strip().splitlines() == [
        f"error: --yardstick: {tmp_path / 'none'}: no such folder"]


def test_bench_refuses_a_folder_without_the_c_source(tmp_path):
    (tmp_path / "nominal.json").write_text("{}")
    result = CliRunner().invoke(app, ["bench", "--yardstick", str(tmp_path)],
                                env={"COLUMNS": "120"})
    assert result.exit_code == 2
    assert result.stderr.strip().splitlines() == [
        f"error: --yardstick: {tmp_path / 'vf_ens.c'}: no such file"]
    (tmp_path / "vf_ens.c").write_text("")
    result = CliRunner().invoke(app, ["bench", "--yardstick", str(tmp_path)],
                                env={"COLUMNS": "120"})
    assert result.exit_code == 2
    assert result.stderr.strip().splitlines() == [
        f"error: --yardstick: {tmp_path / 'nominal.json'}: field 'c' must hold 12 numbers"]


@needs_folder
@needs_gcc
def test_bench_yardstick_json(cache):
    import json

    result = CliRunner().invoke(app, ["bench", "--yardstick", str(FOLDER), "--sizes", "8",
                                      "--duration", "56", "--repeats", "1", "--json"],
                                env={"COLUMNS": "120"})
    assert result.exit_code == 0, result.output
    res = json.loads(result.stdout)
    assert res["gcc"] and res["agreement"]["agree"] and res["steps"] == 5600  # 56 ms at 0.01
    (entry,) = res["sizes"]
    assert entry["n_members"] == 8 and entry["kernel_over_c"] > 0
    run = entry["runs"][0]  # every wall time comes with the process's CPU seconds
    walls = [k for k in run if not k.endswith("_cpu_s")]
    assert walls and all(run[k.replace("_s", "_cpu_s")] > 0 for k in walls)
    assert entry["kernel_over_c_cpu"] > 0


@needs_folder
def test_bench_yardstick_refuses_another_step(tmp_path):
    result = CliRunner().invoke(app, ["bench", "--yardstick", str(FOLDER), "--dt", "0.005"],
                                env={"COLUMNS": "120"})
    assert result.exit_code == 2
    assert "--dt: the yardstick's C code steps at 0.01 ms; got 0.005" in result.output
