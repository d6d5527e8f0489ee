"""The CPU that Taichi's LLVM compiles for: the host's vector instructions, on every x86-64.

Why this module exists. Taichi 1.7 (LLVM 15) optimizes every CPU kernel with a target
machine built from `llvm::sys::getHostCPUName()` and an *empty* feature string, so the
vectorizer's cost model knows only the features that LLVM 15 associates with that name.
On a CPU newer than LLVM 15 (AMD family 1Ah, Zen 5) the name is "generic": the vectorizer
then sees SSE2 only and packs at most two float64 per instruction, although the code
generator (which does receive the host's real feature list) emits VEX-encoded code. On a
Zen 4 the name is "znver3": AVX2, no AVX-512. On an Intel Xeon that LLVM 15 knows, the
name carries AVX-512. That is why the same kernel ran 2.6x the plain C on one machine and
1.0x on another (docs/performance.md, "Target").

What it does. Before `ti.init`, `configure()` reads the host's features (/proc/cpuinfo),
asks LLVM inside Taichi's library for its name of the host, and, where that name implies
fewer vector features than the host has, makes `getHostCPUName` return a micro-architecture
level that matches the host: `x86-64-v3` (AVX2, FMA) or, for AVX-512, the choice in
`AVX512_TARGET`. The code generator still receives the host's exact feature list (every
feature the host lacks is switched off explicitly), so no instruction the host lacks can be
emitted. The override replaces the first bytes of that one function in the loaded library
(found by its symbol in the library's own symbol table); if any step fails (another
platform, a stripped or different Taichi build, a system that forbids writable code), it
is skipped with one warning and Taichi runs as it would have.

The choice is exposed: `VFENSEMBLE_LLVM_CPU=auto` (default, as above), `host` (leave
LLVM's own name), or an LLVM CPU name (used as given; a name whose features the host lacks
is refused).
"""

from __future__ import annotations

import ctypes
import mmap
import os
import platform
import struct
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import SpecError

ENV = "VFENSEMBLE_LLVM_CPU"
SYMBOL = b"_ZN4llvm3sys14getHostCPUNameEv"  # llvm::sys::getHostCPUName()
CONTRACT_ENV = "VFENSEMBLE_FP_CONTRACT"
FMF_SYMBOL = b"_ZN6taichi4lang15TaskCodeGenLLVM18initialize_contextEv"
# llvm::FastMathFlags bits: reassoc 1, nnan 2, ninf 4, nsz 8, arcp 16, contract 32, afn 64.
# Taichi sets reassoc|ninf|nsz (13); with contract (45) a multiply feeding an add may fuse.
FMF_CONTRACT = 13 | 32

# x86-64 micro-architecture levels (the psABI's), as /proc/cpuinfo names the flags.
V3_FLAGS = frozenset({"avx", "avx2", "bmi1", "bmi2", "f16c", "fma", "abm", "movbe"})
V4_FLAGS = V3_FLAGS | {"avx512f", "avx512bw", "avx512cd", "avx512dq", "avx512vl"}

# LLVM 15 CPU names whose implied features include AVX-512 F/BW/CD/DQ/VL, and those with AVX2
# and FMA (names LLVM returns for hosts it knows; Knights Landing/Mill have AVX-512 without
# BW/DQ/VL, so they count as AVX2-or-better here: their own name is kept).
AVX512_NAMES = frozenset({
    "skylake-avx512", "cascadelake", "cooperlake", "cannonlake", "icelake-client",
    "icelake-server", "rocketlake", "tigerlake", "sapphirerapids", "x86-64-v4"})
AVX2_NAMES = AVX512_NAMES | {
    "haswell", "broadwell", "skylake", "alderlake", "raptorlake", "meteorlake",
    "bdver4", "znver1", "znver2", "znver3", "x86-64-v3", "knl", "knm"}

# For a host with AVX-512: "knl" is the one LLVM 15 model with AVX-512 whose tuning does not
# prefer 256-bit vectors, so the vectorizer packs 8 float64 lanes into one zmm register
# (x86-64-v4 and every Xeon model keep 256 bits). Its own extras (AVX-512 ER/PF,
# PREFETCHWT1) only inform the cost model: the code generator receives the host's features,
# where they are switched off. Measured on an AMD EPYC (Zen 5): docs/performance.md.
AVX512_TARGET = "knl"


@dataclass(frozen=True)
class Target:
    """What Taichi's LLVM compiles for in this process."""

    llvm_name: str  # LLVM's own name of the host ("generic" if it does not know it)
    name: str  # the name in force
    level: str  # the host's x86-64 level: "v4", "v3", "v2/v1" or the machine ("aarch64")
    contract: bool = False  # multiply-adds may fuse into FMA (VFENSEMBLE_FP_CONTRACT)

    @property
    def cache_name(self) -> str:
        """The offline cache's folder for kernels compiled for this target."""
        return (self.name or "default") + ("-fma" if self.contract else "")

    @property
    def vector_bits(self) -> int:
        """The width of the float64 vectors the vectorizer plans with (0: not x86-64)."""
        if not self.name:
            return 0
        if self.name in ("knl", "knm"):
            return 512
        return 256 if self.name in AVX2_NAMES else 128


def host_flags(cpuinfo: str = "/proc/cpuinfo") -> frozenset[str]:
    """The CPU feature flags of the first processor in `cpuinfo` (empty if unreadable)."""
    try:
        with open(cpuinfo) as fh:
            for line in fh:
                if line.startswith("flags"):
                    return frozenset(line.split(":", 1)[1].split())
    except OSError:
        pass
    return frozenset()


def host_level(flags: frozenset[str]) -> str:
    if V4_FLAGS <= flags:
        return "v4"
    if V3_FLAGS <= flags:
        return "v3"
    return "v2/v1"


def choose(llvm_name: str, flags: frozenset[str], request: str = "auto") -> str | None:
    """The CPU name to make LLVM use, or None to leave LLVM's own `llvm_name`.

    `request` is the value of VFENSEMBLE_LLVM_CPU: "auto" (the host's level where LLVM's
    name implies less), "host" (no change) or an LLVM CPU name (as given)."""
    if request == "host":
        return None
    if request != "auto":
        return request
    level = host_level(flags)
    if level == "v4" and llvm_name not in AVX512_NAMES:
        return AVX512_TARGET
    if level == "v3" and llvm_name not in AVX2_NAMES:
        return "x86-64-v3"
    return None


# an ELF64 symbol table entry: st_name, st_info, st_other, st_shndx, st_value, st_size
_SYM = np.dtype([("name", "<u4"), ("info", "u1"), ("other", "u1"), ("shndx", "<u2"),
                 ("value", "<u8"), ("size", "<u8")])


def _symbols(path: Path, symbols: tuple[bytes, ...]) -> dict[bytes, tuple[int, int]]:
    """The value (offset in the file's image) and size in bytes of each of `symbols` found
    in the ELF file's .symtab (those not found are left out).

    Taichi's library is about 90 MB with some 90,000 symbols: it is mapped once, not read,
    and its table searched as one array (a few ms on every start instead of 0.1 s)."""
    found: dict[bytes, tuple[int, int]] = {}
    with open(path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as data:
        if data[:4] != b"\x7fELF" or data[4] != 2 or data[5] != 1:  # 64-bit little-endian
            return found
        (shoff,) = struct.unpack_from("<Q", data, 0x28)
        shentsize, shnum = struct.unpack_from("<HH", data, 0x3A)
        sections = [struct.unpack_from("<IIQQQQIIQQ", data, shoff + i * shentsize)
                    for i in range(shnum)]
        for sh in sections:
            if sh[1] != 2 or sh[9] != _SYM.itemsize:  # SHT_SYMTAB
                continue
            str_off, str_size = sections[sh[6]][4], sections[sh[6]][5]
            names = np.frombuffer(data, _SYM, sh[5] // sh[9], sh[4])["name"].copy()
            for symbol in symbols:
                at = data.find(b"\0" + symbol + b"\0", str_off, str_off + str_size)
                while at >= 0 and symbol not in found:  # the name's offset, as symbols refer
                    hit = np.flatnonzero(names == at + 1 - str_off)
                    if hit.size:
                        row = sh[4] + int(hit[0]) * sh[9]
                        value, size = struct.unpack_from("<QQ", data, row + 8)
                        found[symbol] = (int(value), int(size))
                    at = data.find(b"\0" + symbol + b"\0", at + 1, str_off + str_size)
    return found


class _StringRef(ctypes.Structure):
    _fields_ = [("data", ctypes.c_void_p), ("size", ctypes.c_size_t)]


def _library() -> Path:
    """Taichi's compiled core, as mapped into this process (imports taichi)."""
    import taichi  # noqa: F401  (maps the library)
    import taichi._lib.core as core

    folder = Path(core.__file__).parent
    found = sorted(folder.glob("taichi_python*.so"))
    if not found:
        raise OSError(f"no taichi_python*.so in {folder}")
    return found[0].resolve()


def _base_address(path: Path) -> int:
    with open("/proc/self/maps") as fh:
        for line in fh:
            parts = line.split()
            if len(parts) >= 6 and parts[2] == "00000000" and Path(parts[5]) == path:
                return int(parts[0].split("-")[0], 16)
    raise OSError(f"{path} is not mapped into this process")


_keep: list[object] = []  # the returned name's buffer must outlive every LLVM call


def _write_code(address: int, code: bytes) -> None:
    """Write `code` over the loaded library's machine code at `address`."""
    libc = ctypes.CDLL(None, use_errno=True)
    libc.mprotect.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int]
    page = address & ~(os.sysconf("SC_PAGE_SIZE") - 1)
    span = address + len(code) - page
    if libc.mprotect(page, span, 7) != 0:  # PROT_READ | PROT_WRITE | PROT_EXEC
        raise OSError(ctypes.get_errno(), "mprotect refused writable code")
    ctypes.memmove(address, code, len(code))
    libc.mprotect(page, span, 5)  # PROT_READ | PROT_EXEC


def _override(address: int, name: str) -> None:
    """Make the function at `address` return StringRef(name): movabs rax, ptr; mov edx,
    len; ret (a StringRef comes back in rax:rdx)."""
    buf = ctypes.create_string_buffer(name.encode())
    _keep.append(buf)
    _write_code(address, b"\x48\xb8" + struct.pack("<Q", ctypes.addressof(buf))
                + b"\xba" + struct.pack("<I", len(name)) + b"\xc3")


def _contract_site(code: bytes) -> int:
    """The offset in `code` (the machine code of TaskCodeGenLLVM::initialize_context) of
    the fast-math flags' immediate, or -1 unless there is exactly one such store.

    The function ends `if (config.fast_math) builder->FMF = reassoc|ninf|nsz;`, compiled
    to `movl $0xd, 0x60(%reg)` (C7, ModRM mod=01 reg=0 and no SIB, disp8 0x60 = the
    IRBuilder's FastMathFlags, imm32 13)."""
    sites = [i + 3 for i in range(len(code) - 6)
             if code[i] == 0xC7 and code[i + 1] & 0xF8 == 0x40 and code[i + 1] != 0x44
             and code[i + 2:i + 7] == b"\x60\x0d\x00\x00\x00"]
    return sites[0] if len(sites) == 1 else -1


def _enable_contraction(path: Path, base: int, found: tuple[int, int] | None) -> None:
    """Add `contract` to the fast-math flags Taichi's code generator puts on every
    floating-point instruction, so that LLVM fuses a multiply and an add into one FMA.
    `found`: the (value, size) of FMF_SYMBOL in the library's symbol table, or None."""
    if found is None:
        raise OSError(f"{FMF_SYMBOL.decode()} not in the symbol table of {path}")
    value, size = found
    at = _contract_site(ctypes.string_at(base + value, size))
    if at < 0:
        raise OSError("Taichi's fast-math flags are not where Taichi 1.7.4 keeps them")
    _write_code(base + value + at, bytes([FMF_CONTRACT]))


def check_request(name: str, level: str) -> None:
    """Refuse a named target that is unknown here or needs instructions the host lacks."""
    if name not in AVX2_NAMES | {"x86-64", "x86-64-v2", "generic"}:
        raise SpecError(f"{ENV}={name!r}: not an x86-64 CPU name of LLVM 15 that this "
                         f"module knows (use auto, host, x86-64-v3, x86-64-v4 or knl)")
    needs = "v4" if name in AVX512_NAMES | {"knl", "knm"} else (
        "v3" if name in AVX2_NAMES else "v2/v1")
    order = ["v2/v1", "v3", "v4"]
    if order.index(needs) > order.index(level):
        raise SpecError(f"{ENV}={name!r}: this CPU lacks that target's vector instructions "
                         f"(it is x86-64-{level}, {name} needs x86-64-{needs})")


_state: dict[str, Target] = {}


def configure(request: str | None = None, contract: str | None = None) -> Target:
    """Decide, and apply before `ti.init`, the CPU that Taichi's LLVM compiles for and
    whether it fuses multiply-adds.

    Idempotent: the first call decides for the process. `request` defaults to
    $VFENSEMBLE_LLVM_CPU, else "auto"; `contract` to $VFENSEMBLE_FP_CONTRACT, else "on"
    ("off": every multiply and add rounded separately, as Taichi does by itself). Raises
    SpecError (a ValueError) for a name this module does not know, whose vector
    instructions the host lacks, or a contraction setting other than on/off."""
    if "target" not in _state:
        fuse = (contract or os.environ.get(CONTRACT_ENV) or "on").strip().lower()
        if fuse not in ("on", "off"):
            raise SpecError(f"{CONTRACT_ENV}={fuse!r}: use on or off")
        _state["target"] = _decide((request or os.environ.get(ENV) or "auto").strip(),
                                   fuse == "on")
    return _state["target"]


def _warn(reason: str) -> None:
    print(f"warning: Taichi compiles for LLVM's own choice of CPU ({reason}); kernels may "
          f"run without the host's vector width", file=sys.stderr)


def _decide(request: str, contract: bool) -> Target:
    machine = platform.machine().lower()
    if machine not in ("x86_64", "amd64") or not sys.platform.startswith("linux"):
        return Target("", "", machine)  # nothing to override there
    flags = host_flags()
    level = host_level(flags)
    try:
        path = _library()
        found = _symbols(path, (SYMBOL, FMF_SYMBOL))
        if SYMBOL not in found:
            raise OSError(f"{SYMBOL.decode()} not in the symbol table of {path}")
        base = _base_address(path)
        address = base + found[SYMBOL][0]
        ref = ctypes.CFUNCTYPE(_StringRef)(address)()
        llvm_name = ctypes.string_at(ref.data, ref.size).decode()
    except (OSError, ValueError) as exc:
        _warn(f"its name of this CPU is not readable: {exc}")
        return Target("", "", level)
    fused = contract and "fma" in flags and _try_contraction(path, base,
                                                              found.get(FMF_SYMBOL))
    name = choose(llvm_name, flags, request)
    if name is None or name == llvm_name:
        return Target(llvm_name, llvm_name, level, fused)
    check_request(name, level)
    try:
        _override(address, name)
    except OSError as exc:
        _warn(str(exc))
        return Target(llvm_name, llvm_name, level, fused)
    return Target(llvm_name, name, level, fused)


def _try_contraction(path: Path, base: int, found: tuple[int, int] | None) -> bool:
    try:
        _enable_contraction(path, base, found)
    except OSError as exc:
        print(f"warning: Taichi's kernels run without fused multiply-add ({exc})",
              file=sys.stderr)
        return False
    return True


def current() -> Target | None:
    """The target decided in this process, or None before `configure`."""
    return _state.get("target")
