"""The CPU Taichi's LLVM compiles for: the host's vector width on every x86-64 (kernels/target).

The decisive test compiles the default lanes kernel in a fresh process with an empty cache
and reads the machine code Taichi's JIT placed in memory: on a host with AVX-512 (or AVX2)
it must hold packed float64 arithmetic on zmm (ymm) registers. It fails on a build where
Taichi's optimizer plans for SSE2 (LLVM 15's "generic" name of a CPU it does not know)."""

from __future__ import annotations

import json
import os
import platform
import shutil
import subprocess
import sys
import textwrap

import pytest

from vfensemble.kernels import target as tg

X86_LINUX = platform.machine() == "x86_64" and sys.platform.startswith("linux")

ZEN5_FLAGS = frozenset(tg.V4_FLAGS | {"sse2", "avx512vp2intersect"})
HASWELL_FLAGS = frozenset(tg.V3_FLAGS | {"sse2"})


def test_choose_raises_an_unknown_or_weaker_name_to_the_hosts_level():
    assert tg.choose("generic", ZEN5_FLAGS) == tg.AVX512_TARGET  # Zen 5 under LLVM 15
    assert tg.choose("znver3", ZEN5_FLAGS) == tg.AVX512_TARGET  # Zen 4: LLVM 15 says znver3
    assert tg.choose("generic", HASWELL_FLAGS) == "x86-64-v3"
    assert tg.choose("sapphirerapids", ZEN5_FLAGS) is None  # LLVM knows it: left alone
    assert tg.choose("haswell", HASWELL_FLAGS) is None
    assert tg.choose("knl", HASWELL_FLAGS | {"avx512f", "avx512cd"}) is None  # a real KNL
    assert tg.choose("generic", frozenset({"sse2", "sse4_2"})) is None  # nothing better
    assert tg.choose("generic", ZEN5_FLAGS, "host") is None
    assert tg.choose("generic", ZEN5_FLAGS, "x86-64-v4") == "x86-64-v4"


def test_a_named_target_the_host_cannot_run_is_refused():
    with pytest.raises(ValueError, match="lacks that target's vector instructions"):
        tg.check_request("x86-64-v4", "v3")
    with pytest.raises(ValueError, match="not an x86-64 CPU name"):
        tg.check_request("pentium-mmx-turbo", "v4")
    tg.check_request("x86-64-v3", "v4")  # a lower level is allowed


BAD_SETTINGS = [
    (tg.ENV, "pentium-mmx-turbo", f"error: {tg.ENV}='pentium-mmx-turbo': not an x86-64 CPU "
     "name of LLVM 15 that this module knows (use auto, host, x86-64-v3, x86-64-v4 or knl)"),
    (tg.CONTRACT_ENV, "sometimes", f"error: {tg.CONTRACT_ENV}='sometimes': use on or off"),
]


@pytest.mark.skipif(not X86_LINUX, reason="x86-64 Linux only")
@pytest.mark.parametrize("var,value,message", BAD_SETTINGS, ids=["cpu", "contract"])
def test_a_bad_target_setting_is_one_line_and_exit_2(tmp_path, var, value, message):
    env = {**os.environ, var: value, "VFENSEMBLE_CACHE": str(tmp_path)}
    out = subprocess.run([sys.executable, "-m", "vfensemble", "simulate", "--duration", "5",
                          "--out", str(tmp_path / "out")], capture_output=True, text=True,
                         env=env, timeout=300)
    assert out.returncode == 2, out.stderr
    assert out.stderr.strip().splitlines() == [message]
    assert not (tmp_path / "out").exists()


def test_host_level_from_cpuinfo(tmp_path):
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nflags\t\t: " + " ".join(sorted(ZEN5_FLAGS)) + "\n")
    assert tg.host_level(tg.host_flags(str(info))) == "v4"
    assert tg.host_flags(str(tmp_path / "missing")) == frozenset()


PROBE = textwrap.dedent("""
    import ctypes, json, sys
    import numpy as np
    from vfensemble.kernels import init
    from vfensemble.kernels.target import current
    from vfensemble.run.simulate import simulate
    from vfensemble.model.params import nominal
    init("cpu", 1)
    simulate(nominal(), duration_ms=1.0)  # compiles and runs the default (lanes) kernel
    code = b""
    for line in open("/proc/self/maps"):
        parts = line.split()
        if "x" in parts[1] and len(parts) < 6:  # anonymous executable memory: the JIT's
            lo, hi = (int(x, 16) for x in parts[0].split("-"))
            code += ctypes.string_at(lo, hi - lo)
    open(sys.argv[1], "wb").write(code)
    t = current()
    print(json.dumps({"name": t.name, "llvm": t.llvm_name, "level": t.level,
                      "bits": t.vector_bits, "contract": t.contract}))
""")


@pytest.mark.skipif(not X86_LINUX, reason="x86-64 Linux only")
@pytest.mark.skipif(shutil.which("objdump") is None, reason="objdump (binutils) not found")
def test_the_jit_code_uses_the_hosts_vector_registers(tmp_path):
    level = tg.host_level(tg.host_flags())
    if level == "v2/v1":
        pytest.skip("this CPU has no AVX2")
    script = tmp_path / "probe.py"
    script.write_text(PROBE)
    code = tmp_path / "jit.bin"
    env = {**os.environ, "VFENSEMBLE_CACHE": str(tmp_path / "cache")}  # compile afresh
    env.pop(tg.ENV, None)
    env.pop(tg.CONTRACT_ENV, None)
    out = subprocess.run([sys.executable, str(script), str(code)], capture_output=True,
                         text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr
    info = json.loads(out.stdout.strip().splitlines()[-1])
    asm = subprocess.run(["objdump", "-D", "-b", "binary", "-mi386:x86-64", str(code)],
                         capture_output=True, text=True, check=True).stdout
    reg = "zmm" if info["bits"] == 512 else "ymm"
    packed = [ln for ln in asm.splitlines()
              if any(f"\tv{op}pd " in ln for op in ("mul", "add", "sub")) and f"%{reg}" in ln]
    fused = [ln for ln in asm.splitlines() if "\tvf" in ln and "pd " in ln and f"%{reg}" in ln
             and any(op in ln for op in ("madd", "msub"))]
    assert info["bits"] >= 256, info
    assert len(packed) + len(fused) >= 100, (
        f"{len(packed)} packed float64 instructions and {len(fused)} packed FMA on {reg} in "
        f"the JIT code (target {info})")
    # the host has FMA (every AVX2 CPU does): multiply-adds are fused (about 150 in the stage
    # block; 0 with VFENSEMBLE_FP_CONTRACT=off, Taichi's own behaviour)
    assert info["contract"], info
    assert len(fused) >= 50, f"{len(fused)} packed FMA on {reg} in the JIT code"


def test_the_contraction_patch_finds_exactly_taichis_flag_store():
    store = b"\xc7\x40\x60\x0d\x00\x00\x00"  # movl $0xd, 0x60(%rax)
    code = b"\x90" * 5 + store + b"\xc3"
    assert tg._contract_site(code) == 5 + 3  # the immediate's byte
    assert tg._contract_site(b"\x90" * 12) == -1  # another build: left alone
    assert tg._contract_site(code + store) == -1  # ambiguous: left alone
    assert tg._contract_site(code.replace(b"\x40", b"\x44")) == -1  # a SIB form: not ours
    assert tg.FMF_CONTRACT == 0x2D  # reassoc | ninf | nsz | contract
