"""The Taichi ensemble integrator of the segmented body-cover family (docs/model.md §1).

One kernel integrates every member with fixed-step classic RK4 (t = k·dt) and writes
decimated outputs. One kernel is compiled per (n, body, aero) and reused for any ensemble
size and duration: every per-member quantity travels as an ndarray argument.

Launches are bounded: a call advances every member from step `step0` to `step1`, so that the
caller can slice a long run into launches of bounded wall time (Python only sees Ctrl-C
between launches). The contact, pressure and damping switches are selects, not branches.

Two forms of the same kernel (`build`): one member per loop iteration, and W members per
block in SIMD lanes (the default on the CPU for n <= LANES_MAX_N), where each block copies
its members' constants and states into local arrays and every RK4 stage is one branch-free
loop over the lanes that LLVM vectorizes.

State layout of one member, per fold f (0 = left, 1 = right), S = 4 (2n + 1) values:
positions `[f*(2n+1) + l*n + i]` for layer l (0 lower, 1 upper) and segment i, the body at
`f*(2n+1) + 2n`; velocities follow at offset 2 (2n + 1).
"""


import warnings
from dataclasses import dataclass
from functools import cache

import numpy as np

from ..model.params import layout
from .backend import init, initialized, precision, real
from .target import current as current_target

RHO_AIR = 1.14e-3  # g/cm^3, thesis eq. 2.14

# The index helpers below are plain Python evaluated at compile time on static indices;
# Taichi warns about every such call, which is expected here.
warnings.filterwarnings("ignore", message=".*Calling non-taichi function.*")


@dataclass(frozen=True)
class StateLayout:
    """Index constants of the state vector for n segments."""

    n: int

    @property
    def per_fold(self) -> int:
        return 2 * self.n + 1

    @property
    def n_pos(self) -> int:
        return 2 * self.per_fold

    @property
    def size(self) -> int:
        return 2 * self.n_pos

    def pos(self, f: int, l: int, i: int) -> int:
        return f * self.per_fold + l * self.n + i

    def body(self, f: int) -> int:
        return f * self.per_fold + 2 * self.n

    def names(self) -> list[str]:
        seg = [f"seg{i + 1}" for i in range(self.n)]
        if self.n == 3:
            seg = ["ventral", "medial", "dorsal"]
        pos = []
        for fold in ("left", "right"):
            for layer in ("lower", "upper"):
                pos += [f"x_{fold}_{layer}_{s}" for s in seg]
            pos.append(f"x_{fold}_body")
        return pos + ["v" + p[1:] for p in pos]


def aero_names(n: int) -> list[str]:
    """Columns of the aerodynamic output: total areas, per-segment areas, pressures, flow."""
    return (["area_lower", "area_upper"] + [f"area_lower_{i + 1}" for i in range(n)]
            + [f"area_upper_{i + 1}" for i in range(n)]
            + [f"pressure_{i + 1}" for i in range(n)] + ["flow"])


# Kernel constants per member: per cover mass q = (f*2 + l)*n + i, then per fold, per segment.
MASS_COLUMNS = ("inv_m", "k", "b_open", "b_closed", "c", "d", "kappa_prev", "kappa_next",
                "kappa_s", "drive")
FOLD_COLUMNS = ("inv_m_body", "k_body", "b_body")


def columns(n: int) -> dict[str, int]:
    """First column of each kernel constant in the rows made by `constants()`."""
    cols, start = {}, 0
    for name in MASS_COLUMNS:
        cols[name] = start
        start += 4 * n
    for name in FOLD_COLUMNS:
        cols[name] = start
        start += 2
    cols["L"] = start
    cols["Ps"] = start + n
    cols["size"] = start + n + 1
    return cols


def constants(values: np.ndarray, n: int) -> np.ndarray:
    """Per-member kernel constants (N, columns(n)["size"]) from parameter rows (N, P).

    Damping ratios become coefficients b = 2ζ√(mk) (thesis eqs. 4.2-4.4), masses their
    inverses, and the lower masses' driving area L_i·w_i is precomputed (eq. 3.1).
    """
    lay = layout(n)
    v = np.asarray(values, dtype=np.float64)
    N = v.shape[0]

    def field(name: str) -> np.ndarray:
        return v[:, lay.slices[name]]

    m, k = field("m"), field("k")
    root = np.sqrt(m * k)
    kappa = field("kappa").reshape(N, 2, 2, n + 1)
    L, w = field("L"), field("w")
    drive = np.zeros((N, 2, 2, n))
    drive[:, :, 0, :] = (L * w)[:, None, :]
    per_mass = dict(
        inv_m=1.0 / m, k=k, b_open=field("zeta_open") * (2.0 * root),
        b_closed=field("zeta_closed") * (2.0 * root), c=field("c"), d=field("d"),
        kappa_prev=kappa[..., :n].reshape(N, -1), kappa_next=kappa[..., 1:].reshape(N, -1),
        kappa_s=np.repeat(field("kappa_s").reshape(N, 2, 1, n), 2, axis=2).reshape(N, -1),
        drive=drive.reshape(N, -1))
    mb, kb = field("m_body"), field("k_body")
    per_fold = dict(inv_m_body=1.0 / mb, k_body=kb,
                    b_body=field("zeta_body") * (2.0 * np.sqrt(mb * kb)))
    parts = ([per_mass[c] for c in MASS_COLUMNS] + [per_fold[c] for c in FOLD_COLUMNS]
             + [L, field("Ps")])
    return np.ascontiguousarray(np.concatenate(parts, axis=1))


@cache
def _pressure():
    """The glottal pressure of one segment or of the whole glottis, shared by both kernels:
    docs/model.md, eqs. 3.6-3.8 (four cases), as selects: lower closed
    0, upper closed Ps, convergent Ps(1 - r^2), divergent 0 (jet separates)."""
    ti = init()

    @ti.func
    def pressure(a_lo, a_up, ps):
        r = a_up / ti.select(a_lo > 0.0, a_lo, 1.0)
        p_open = ti.select(a_up <= 0.0, ps, ti.select(a_up < a_lo, ps * (1.0 - r * r), 0.0))
        return ti.select(a_lo > 0.0, p_open, 0.0)

    return pressure


# Taichi 1.7's CPU backend splits a parallel loop into tasks of 512 iterations, so a loop
# of 512 items or fewer runs on one thread (measured: 500 lanes blocks, 1000 members, took
# one core). Every kernel therefore loops over `items * spread` iterations and works on each
# spread-th one: run_chunk picks spread so that about SPREAD_ITERATIONS iterations, some 16
# tasks of ~1/16 of the items each, go to the thread pool (docs/performance.md).
SPREAD_ITERATIONS = 8192


def spread_for(items: int) -> int:
    """Iterations per item of a kernel's parallel loop over `items` members or blocks."""
    return max(1, -(-SPREAD_ITERATIONS // max(1, items)))


# Members per block of the lanes kernel: two vector registers of float64 lanes where the
# vectorizer plans with 512-bit vectors (16: with the RK4 stages unrolled, 1.4x faster than
# 8 lanes and 1.5x faster than 8 with a stage loop), else 4 (256-bit AVX2, where 8 ran no
# faster; on 128-bit SSE2 two 2-wide halves). Measured in docs/performance.md.
LANES = 4
LANES_512 = 16
# n up to which the lanes kernel is the default (docs/performance.md, per-n table).
LANES_MAX_N = 3


def default_lanes(n: int, arch: str = "cpu") -> int:
    """Members per block of the kernel that runs n segments on `arch` by default (0: one
    member per loop iteration). Lanes feed a CPU's vector units; on a GPU every thread
    already is a lane (the lanes form is not measured there)."""
    if n > LANES_MAX_N or arch != "cpu":
        return 0
    target = current_target()
    lanes = LANES_512 if target is not None and target.vector_bits == 512 else LANES
    return 2 * lanes if precision() == "f32" else lanes  # one register holds twice the f32


def build(n: int, body: str, aero: str, shared: bool = False, lanes: int | None = None):
    """Compile (lazily, on first call) the integrator for one (n, body, aero).

    `lanes` members per block run in SIMD lanes (`integrate_lanes`); `lanes=0` builds
    the one-member-per-iteration form; None: `default_lanes` of n on the initialised arch.
    The bench also measures the other form, and `shared=True`: every constant but the
    masses and the body-cover stiffnesses read from member 0 instead of per member, as a
    plain C integrator with shared parameters does. Every form has the same contract.
    """
    return _build(n, body, aero, bool(shared), lanes_for(n, lanes))


def lanes_for(n: int, lanes: int | None) -> int:
    """`lanes`, or where None the `default_lanes` of n on the initialised arch."""
    return default_lanes(n, (initialized() or ("cpu",))[0]) if lanes is None else int(lanes)


@cache
def _build(n: int, body: str, aero: str, shared: bool, lanes: int = 0):
    ti = init()
    fp = real()  # f64, or f32 where the process chose it (backend.init)
    sl = StateLayout(n)
    S, V = sl.size, sl.n_pos
    col = columns(n)
    moving = body == "moving"
    seg_aero = aero == "segment"
    n_aero = len(aero_names(n))
    o_im, o_k, o_bo, o_bc = col["inv_m"], col["k"], col["b_open"], col["b_closed"]
    o_c, o_d, o_kp, o_kn = col["c"], col["d"], col["kappa_prev"], col["kappa_next"]
    o_ks, o_dr, o_imb, o_kb = col["kappa_s"], col["drive"], col["inv_m_body"], col["k_body"]
    o_bb, o_L, o_ps = col["b_body"], col["L"], col["Ps"]

    def fls(f, l, i):  # flat index of (fold, layer, segment)
        return (f * 2 + l) * n + i

    @ti.func
    def cs(C: ti.template(), mbr, j: ti.template()):
        """Constant column j of member mbr; member 0's in the shared variant. In the lanes
        form C is one member's constants as a local vector (mbr unused)."""
        v = 0.0
        if ti.static(lanes):
            v = C[j]
        elif ti.static(shared):
            v = C[0, j]
        else:
            v = C[mbr, j]
        return v

    @ti.func
    def cm(C: ti.template(), mbr, j: ti.template()):
        """Constant column j of member mbr, per member in every variant (m and k)."""
        v = 0.0
        if ti.static(lanes):
            v = C[j]
        else:
            v = C[mbr, j]
        return v

    pressure = _pressure()

    @ti.func
    def gaps(C: ti.template(), mbr, y):
        """g_βi = (x^R + d^R) + (x^L + d^L) for every layer and segment (eq. 3.1)."""
        g = ti.Vector.zero(fp, 2 * n)
        for la in ti.static(range(2)):
            for i in ti.static(range(n)):
                g[la * n + i] = (y[sl.pos(1, la, i)] + cs(C, mbr, o_d + fls(1, la, i))
                                 + y[sl.pos(0, la, i)] + cs(C, mbr, o_d + fls(0, la, i)))
        return g

    @ti.func
    def pressures(C: ti.template(), mbr, g):
        ps = cs(C, mbr, o_ps)
        p = ti.Vector.zero(fp, n)
        if ti.static(seg_aero):
            for i in ti.static(range(n)):
                L = cs(C, mbr, o_L + i)
                p[i] = pressure(L * ti.max(g[i], 0.0), L * ti.max(g[n + i], 0.0), ps)
        else:
            a_lo = 0.0
            a_up = 0.0
            for i in ti.static(range(n)):
                L = cs(C, mbr, o_L + i)
                a_lo += L * ti.max(g[i], 0.0)
                a_up += L * ti.max(g[n + i], 0.0)
            pg = pressure(a_lo, a_up, ps)
            for i in ti.static(range(n)):
                p[i] = pg
        return p

    @ti.func
    def rhs(C: ti.template(), mbr, y):
        """Equations of motion of docs/model.md (eqs. 3.1-3.5) of member mbr."""
        dy = ti.Vector.zero(fp, S)
        g = gaps(C, mbr, y)
        p = pressures(C, mbr, g)
        for f in ti.static(range(2)):
            xb = 0.0
            vb = 0.0
            if ti.static(moving):
                xb = y[sl.body(f)]
                vb = y[V + sl.body(f)]
            fb = 0.0  # reaction of the cover on the body
            for la in ti.static(range(2)):
                for i in ti.static(range(n)):
                    q = sl.pos(f, la, i)
                    m = fls(f, la, i)
                    x = y[q]
                    v = y[V + q]
                    gi = g[la * n + i]
                    # ζ switches per mass while its segment is closed
                    b = ti.select(gi <= 0.0, cs(C, mbr, o_bc + m), cs(C, mbr, o_bo + m))
                    spring = b * (v - vb) + cm(C, mbr, o_k + m) * (x - xb)
                    x_prev = 0.0  # cartilage anchor
                    if ti.static(i > 0):
                        x_prev = y[sl.pos(f, la, i - 1)]
                    x_next = 0.0
                    if ti.static(i < n - 1):
                        x_next = y[sl.pos(f, la, i + 1)]
                    force = (-spring - cs(C, mbr, o_kp + m) * (x - x_prev)
                             - cs(C, mbr, o_kn + m) * (x - x_next)
                             - cs(C, mbr, o_ks + m) * (x - y[sl.pos(f, 1 - la, i)])
                             # the collision spring pushes both folds apart while g < 0
                             - cs(C, mbr, o_c + m) * ti.min(gi, 0.0))
                    if ti.static(la == 0):  # only lower masses are driven
                        force += cs(C, mbr, o_dr + m) * p[i]
                    dy[q] = v
                    dy[V + q] = force * cm(C, mbr, o_im + m)
                    fb += spring
            if ti.static(moving):
                qb = sl.body(f)
                fb -= cs(C, mbr, o_bb + f) * vb + cs(C, mbr, o_kb + f) * xb
                dy[qb] = vb
                dy[V + qb] = fb * cs(C, mbr, o_imb + f)
        return dy

    @ti.func
    def observe(C: ti.template(), mbr, y, E: ti.template(), em, s):
        """What the camera sees (docs/model.md §2): the edge nearest the axis, into row
        em of E."""
        for i in ti.static(range(n)):
            e = ti.Vector([0.0, 0.0])
            for f in ti.static(range(2)):
                e[f] = ti.min(y[sl.pos(f, 0, i)] + cs(C, mbr, o_d + fls(f, 0, i)),
                              y[sl.pos(f, 1, i)] + cs(C, mbr, o_d + fls(f, 1, i)))
            if e[0] + e[1] > 0.0:
                E[em, s, i] = -e[0]
                E[em, s, n + i] = e[1]
            else:
                contact = 0.5 * (e[1] - e[0])
                E[em, s, i] = contact
                E[em, s, n + i] = contact

    @ti.func
    def record_aero(C: ti.template(), mbr, y, A: ti.template(), em, s):
        g = gaps(C, mbr, y)
        p = pressures(C, mbr, g)
        a_lo = 0.0
        a_up = 0.0
        a_min = 0.0
        for i in ti.static(range(n)):
            L = cs(C, mbr, o_L + i)
            al = L * ti.max(g[i], 0.0)
            au = L * ti.max(g[n + i], 0.0)
            A[em, s, 2 + i] = al
            A[em, s, 2 + n + i] = au
            A[em, s, 2 + 2 * n + i] = p[i]
            a_lo += al
            a_up += au
            a_min += ti.min(al, au)
        A[em, s, 0] = a_lo
        A[em, s, 1] = a_up
        if ti.static(not seg_aero):
            a_min = ti.min(a_lo, a_up)
        A[em, s, n_aero - 1] = a_min * ti.sqrt(2.0 * cs(C, mbr, o_ps) / RHO_AIR)  # eq. 2.14

    @ti.kernel
    def integrate(C: ti.types.ndarray(dtype=fp, ndim=2),
                  Y: ti.types.ndarray(dtype=fp, ndim=2),
                  E: ti.types.ndarray(dtype=fp, ndim=3),
                  X: ti.types.ndarray(dtype=fp, ndim=3),
                  A: ti.types.ndarray(dtype=fp, ndim=3),
                  status: ti.types.ndarray(dtype=ti.i32, ndim=1),
                  step0: ti.i32, step1: ti.i32, last: ti.i32, decim: ti.i32, dt: fp,
                  bound: fp, want_states: ti.i32, want_aero: ti.i32, spread: ti.i32):
        """Advance every healthy member from step step0 to step1 (its state Y in place).

        C (N, constants), Y (N, S). Output sample s is the state after s·decim steps,
        written for the steps in [step0, step1), and at step1 too when `last`. status[mbr]
        is -1 while healthy, else the step at which the state turned non-finite or left
        |x| <= bound (cm): that member stops there (Y keeps that state) and writes nothing
        more; the caller fills its later samples with NaN.
        """
        for it in range(C.shape[0] * spread):  # see SPREAD_ITERATIONS
            if it % spread == 0:
                mbr = it // spread
                if status[mbr] < 0:
                    y = ti.Vector.zero(fp, S)
                    for j in ti.static(range(S)):
                        y[j] = Y[mbr, j]
                    n_out = E.shape[1]
                    half = 0.5 * dt
                    sixth = dt / 6.0
                    for step in range(step0, step1 + 1):
                        if step % decim == 0 and (step < step1 or last != 0):
                            s = step // decim
                            if s < n_out:
                                observe(C, mbr, y, E, mbr, s)
                                if want_states != 0:
                                    for j in ti.static(range(S)):
                                        X[mbr, s, j] = y[j]
                                if want_aero != 0:
                                    record_aero(C, mbr, y, A, mbr, s)
                        if step == step1:
                            break
                        k1 = rhs(C, mbr, y)
                        k2 = rhs(C, mbr, y + half * k1)
                        k3 = rhs(C, mbr, y + half * k2)
                        k4 = rhs(C, mbr, y + dt * k3)
                        y = y + sixth * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
                        ok = True
                        for j in ti.static(range(V)):
                            if not (ti.abs(y[j]) <= bound):  # also catches NaN
                                ok = False
                        if not ok:
                            status[mbr] = step + 1
                            break
                    for j in ti.static(range(S)):
                        Y[mbr, j] = y[j]

    if not lanes:
        return integrate
    W = lanes
    NC = col["size"]
    per_member = set(range(o_im, o_im + 4 * n)) | set(range(o_k, o_k + 4 * n))

    @ti.kernel
    def integrate_lanes(C: ti.types.ndarray(dtype=fp, ndim=2),
                        Y: ti.types.ndarray(dtype=fp, ndim=2),
                        E: ti.types.ndarray(dtype=fp, ndim=3),
                        X: ti.types.ndarray(dtype=fp, ndim=3),
                        A: ti.types.ndarray(dtype=fp, ndim=3),
                        status: ti.types.ndarray(dtype=ti.i32, ndim=1),
                        step0: ti.i32, step1: ti.i32, last: ti.i32, decim: ti.i32,
                        dt: fp, bound: fp, want_states: ti.i32, want_aero: ti.i32,
                        spread: ti.i32):
        """The contract of `integrate`, W members per block in SIMD lanes.

        Each block copies its members' constants and states into local (column, lane)
        arrays once per launch; every RK4 stage then runs one lane loop whose body is one
        member's right-hand side, and LLVM vectorizes it across the lanes. The four stages are
        unrolled (the right-hand side generated four times): with 16 lanes on AVX-512 that
        ran 1.5x faster than a run-time stage loop, for about 3x the compile time
        (docs/performance.md). Lanes past N run copies of member
        N - 1 and write nothing; a lane that stops (status >= 0) writes its state into Y at
        once and computes on from zeros, so it never feeds its blow-up on.
        """
        N = C.shape[0]
        for it in range((N + W - 1) // W * spread):  # see SPREAD_ITERATIONS
            if it % spread == 0:
                blk = it // spread
                Cl = ti.Matrix.zero(fp, NC, W)
                Yl = ti.Matrix.zero(fp, S, W)
                Kl = ti.Matrix.zero(fp, S, W)  # the last RK4 stage's slopes
                Al = ti.Matrix.zero(fp, S, W)  # their weighted sum
                alive = ti.Vector.zero(ti.i32, W)
                bad = ti.Vector.zero(ti.i32, W)
                n_alive = 0
                for l in range(W):
                    mbr = ti.min(blk * W + l, N - 1)
                    for j in ti.static(range(NC)):
                        if ti.static(shared and j not in per_member):
                            Cl[j, l] = C[0, j]
                        else:
                            Cl[j, l] = C[mbr, j]
                    if blk * W + l < N and status[mbr] < 0:
                        alive[l] = 1
                        n_alive += 1
                        for j in ti.static(range(S)):
                            Yl[j, l] = Y[mbr, j]
                n_out = E.shape[1]
                half = 0.5 * dt
                sixth = dt / 6.0
                step = step0
                while n_alive > 0:
                    if step % decim == 0 and (step < step1 or last != 0):
                        s = step // decim
                        if s < n_out:
                            for l in range(W):
                                if alive[l] != 0:
                                    mbr = blk * W + l
                                    y = ti.Vector([Yl[j, l] for j in ti.static(range(S))])
                                    c = ti.Vector([Cl[j, l] for j in ti.static(range(NC))])
                                    observe(c, l, y, E, mbr, s)
                                    if want_states != 0:
                                        for j in ti.static(range(S)):
                                            X[mbr, s, j] = y[j]
                                    if want_aero != 0:
                                        record_aero(c, l, y, A, mbr, s)
                    if step == step1:
                        break
                    for stage in ti.static(range(4)):  # classic RK4: k at y + h·(previous k)
                        h = 0.0 if ti.static(stage == 0) else (
                            dt if ti.static(stage == 3) else half)
                        wk = 1.0 if ti.static(stage == 0 or stage == 3) else 2.0
                        keep = 0.0 if ti.static(stage == 0) else 1.0
                        for l in range(W):  # the loops LLVM vectorizes: keep them branch-free
                            c = ti.Vector([Cl[j, l] for j in ti.static(range(NC))])
                            yt = ti.Vector([Yl[j, l] + h * Kl[j, l] for j in ti.static(range(S))])
                            k = rhs(c, l, yt)
                            for j in ti.static(range(S)):
                                Kl[j, l] = k[j]
                                Al[j, l] = keep * Al[j, l] + wk * k[j]
                    n_bad = 0
                    for l in range(W):
                        y = ti.Vector([Yl[j, l] + sixth * Al[j, l] for j in ti.static(range(S))])
                        b = 0
                        for j in ti.static(range(V)):
                            b |= ti.select(ti.abs(y[j]) <= bound, 0, 1)  # also catches NaN
                        for j in ti.static(range(S)):
                            Yl[j, l] = y[j]
                        bad[l] = b & alive[l]
                        n_bad += b  # a stopped lane that left the bound again is zeroed again
                    step += 1
                    if n_bad > 0:  # rare: stop the lanes that left the bound
                        for l in range(W):
                            if bad[l] != 0:
                                status[blk * W + l] = step
                                alive[l] = 0
                                n_alive -= 1
                                for j in ti.static(range(S)):
                                    Y[blk * W + l, j] = Yl[j, l]
                            if alive[l] == 0:
                                for j in ti.static(range(S)):
                                    Yl[j, l] = 0.0
                                    Kl[j, l] = 0.0
                                    Al[j, l] = 0.0
                for l in range(W):
                    if alive[l] != 0:
                        for j in ti.static(range(S)):
                            Y[blk * W + l, j] = Yl[j, l]

    return integrate_lanes


# n above which the looped kernel is built: the unrolled one's compile time grows steeply
# with n, the looped one's slowly (docs/performance.md).
UNROLL_MAX_N = 5
# members per block of the looped kernel: 4 ran 1.6-1.7x one at n = 10 and 30, 8 no faster
# than one at n = 10 (docs/performance.md, per-n table)
LOOPED_LANES = 4


def build_looped(n: int, body: str, aero: str, shared: bool = False, lanes: int | None = None):
    """Compile the looped integrator for one (n, body, aero), for large n.

    The same equations, but Taichi sees one cover mass at a time: masses, segments, RK4
    stages and state rows are run-time loops over local arrays, so the code size, and the
    compile time, do not grow with n. Arrays are laid out `[block, row, lane]`, `lanes`
    members per block (None: LOOPED_LANES), each row a vector of lanes that LLVM packs into
    vector instructions.
    """
    return _build_looped(n, body, aero, bool(shared), int(lanes or LOOPED_LANES))


@cache
def _build_looped(n: int, body: str, aero: str, shared: bool, lanes: int = 1):
    ti = init()
    fp = real()
    W = lanes
    sl = StateLayout(n)
    S, V, PF = sl.size, sl.n_pos, sl.per_fold
    col = columns(n)
    moving = body == "moving"
    seg_aero = aero == "segment"
    n_aero = len(aero_names(n))
    per_member = ("inv_m", "k")

    @ti.func
    def row(M: ti.template(), r):
        return ti.Vector([M[r, l] for l in ti.static(range(W))])

    @ti.func
    def put(M: ti.template(), r, v):
        for l in ti.static(range(W)):
            M[r, l] = v[l]

    @ti.func
    def cst(C: ti.template(), blk, name: ti.template(), idx):
        """Constant `name`[idx] of every lane (member 0's for all in the shared variant)."""
        v = ti.Vector.zero(fp, W)
        if ti.static(shared and name not in per_member):
            v = ti.Vector([C[0, col[name] + idx, 0] for _ in ti.static(range(W))])
        else:
            v = ti.Vector([C[blk, col[name] + idx, l] for l in ti.static(range(W))])
        return v

    pressure = _pressure()

    @ti.func
    def aero_state(C: ti.template(), blk, y: ti.template(), g: ti.template(),
                   p: ti.template()):
        """Gaps g_βi (eq. 3.1) into g[l*n + i], pressures (eqs. 3.6-3.8) into p[i]."""
        for la in range(2):
            for i in range(n):
                gl = (row(y, PF + la * n + i) + cst(C, blk, "d", (2 + la) * n + i)
                      + row(y, la * n + i) + cst(C, blk, "d", la * n + i))
                put(g, la * n + i, gl)
        ps = cst(C, blk, "Ps", 0)
        if ti.static(seg_aero):
            for i in range(n):
                L = cst(C, blk, "L", i)
                put(p, i, pressure(L * ti.max(row(g, i), 0.0), L * ti.max(row(g, n + i), 0.0),
                                   ps))
        else:
            a_lo = ti.Vector.zero(fp, W)
            a_up = ti.Vector.zero(fp, W)
            for i in range(n):
                L = cst(C, blk, "L", i)
                a_lo += L * ti.max(row(g, i), 0.0)
                a_up += L * ti.max(row(g, n + i), 0.0)
            pg = pressure(a_lo, a_up, ps)
            for i in range(n):
                put(p, i, pg)

    @ti.func
    def rhs(C: ti.template(), blk, y: ti.template(), dy: ti.template(), o,
            g: ti.template(), p: ti.template(), fb: ti.template()):
        """Equations of motion of docs/model.md (eqs. 3.1-3.5): dy[o + j] = ẏ_j."""
        aero_state(C, blk, y, g, p)
        for f in range(2):
            put(fb, f, ti.Vector.zero(fp, W))
        for mq in range(4 * n):  # cover mass mq = (f*2 + l)*n + i
            f = mq // (2 * n)
            la = (mq // n) % 2
            i = mq % n
            q = f * PF + la * n + i
            x = row(y, q)
            v = row(y, V + q)
            xb = ti.Vector.zero(fp, W)
            vb = ti.Vector.zero(fp, W)
            if ti.static(moving):
                xb = row(y, f * PF + 2 * n)
                vb = row(y, V + f * PF + 2 * n)
            gi = row(g, la * n + i)
            # ζ switches per mass while its segment is closed
            b = ti.select(gi <= 0.0, cst(C, blk, "b_closed", mq), cst(C, blk, "b_open", mq))
            spring = b * (v - vb) + cst(C, blk, "k", mq) * (x - xb)
            # cartilage anchors at both ends: a neighbour of 0 (masked, any valid row read)
            x_prev = row(y, q - ti.select(i > 0, 1, 0)) * ti.select(i > 0, 1.0, 0.0)
            x_next = row(y, q + ti.select(i < n - 1, 1, 0)) * ti.select(i < n - 1, 1.0, 0.0)
            p_i = row(p, i)
            force = (-spring - cst(C, blk, "kappa_prev", mq) * (x - x_prev)
                     - cst(C, blk, "kappa_next", mq) * (x - x_next)
                     - cst(C, blk, "kappa_s", mq) * (x - row(y, f * PF + (1 - la) * n + i))
                     # the collision spring pushes both folds apart while g < 0
                     - cst(C, blk, "c", mq) * ti.min(gi, 0.0)
                     # only lower masses are driven: the upper ones' drive constant is 0
                     + cst(C, blk, "drive", mq) * p_i)
            put(dy, o + q, v)
            put(dy, o + V + q, force * cst(C, blk, "inv_m", mq))
            put(fb, f, row(fb, f) + spring)
        for f in ti.static(range(2)):
            qb = f * PF + 2 * n
            if ti.static(moving):
                xb = row(y, qb)
                vb = row(y, V + qb)
                fbf = row(fb, f) - (cst(C, blk, "b_body", f) * vb + cst(C, blk, "k_body", f) * xb)
                put(dy, o + qb, vb)
                put(dy, o + V + qb, fbf * cst(C, blk, "inv_m_body", f))
            else:
                put(dy, o + qb, ti.Vector.zero(fp, W))
                put(dy, o + V + qb, ti.Vector.zero(fp, W))

    @ti.func
    def advance(y: ti.template(), k4: ti.template(), r, sixth, bound):
        """Row r of the RK4 update; 1 in the lanes where a position left the bound."""
        yr = row(y, r) + sixth * (row(k4, r) + 2.0 * row(k4, S + r) + 2.0 * row(k4, 2 * S + r)
                                  + row(k4, 3 * S + r))
        put(y, r, yr)
        bad = ti.Vector.zero(ti.i32, W)
        if r < V:
            bad = ti.select(ti.abs(yr) <= bound, 0, 1)  # NaN is bad too
        return bad

    @ti.kernel
    def integrate(C: ti.types.ndarray(dtype=fp, ndim=3),
                  Y: ti.types.ndarray(dtype=fp, ndim=3),
                  F: ti.types.ndarray(dtype=fp, ndim=3),
                  E: ti.types.ndarray(dtype=fp, ndim=3),
                  X: ti.types.ndarray(dtype=fp, ndim=3),
                  A: ti.types.ndarray(dtype=fp, ndim=3),
                  status: ti.types.ndarray(dtype=ti.i32, ndim=2),
                  step0: ti.i32, step1: ti.i32, last: ti.i32, decim: ti.i32, dt: fp,
                  bound: fp, want_states: ti.i32, want_aero: ti.i32, spread: ti.i32):
        """Advance every block from step step0 to step1 (its state Y updated in place).

        C (blocks, constants, lanes), Y and F (blocks, S, lanes), status (blocks, lanes);
        outputs E, X, A indexed by member = block·lanes + lane. Output sample s is the state
        after s·decim steps, written for the steps in [step0, step1), and at step1 when
        `last`. status = -1 while healthy, else the step at which the state turned
        non-finite or left |x| <= bound (cm): that state goes to F, the lane computes on
        from zeros (never on its blow-up) and its outputs are the caller's to overwrite.
        """
        for it in range(C.shape[0] * spread):  # see SPREAD_ITERATIONS
            if it % spread == 0:
                blk = it // spread
                y = ti.Matrix.zero(fp, S, W)
                ys = ti.Matrix.zero(fp, S, W)
                k4 = ti.Matrix.zero(fp, 4 * S, W)
                g = ti.Matrix.zero(fp, 2 * n, W)
                p = ti.Matrix.zero(fp, n, W)
                fb = ti.Matrix.zero(fp, 2, W)
                alive = ti.Vector.zero(ti.i32, W)
                for r in range(S):
                    for l in ti.static(range(W)):
                        y[r, l] = Y[blk, r, l]
                n_alive = 0
                for l in ti.static(range(W)):
                    alive[l] = ti.select(status[blk, l] < 0, 1, 0)
                    n_alive += alive[l]
                n_out = E.shape[1]
                half = 0.5 * dt
                sixth = dt / 6.0
                step = step0
                while n_alive > 0:
                    if step % decim == 0 and (step < step1 or last != 0):
                        s = step // decim
                        if s < n_out:
                            for i in range(n):
                                e0 = ti.min(row(y, i) + cst(C, blk, "d", i),
                                            row(y, n + i) + cst(C, blk, "d", n + i))
                                e1 = ti.min(row(y, PF + i) + cst(C, blk, "d", 2 * n + i),
                                            row(y, PF + n + i) + cst(C, blk, "d", 3 * n + i))
                                contact = 0.5 * (e1 - e0)
                                is_open = e0 + e1 > 0.0
                                left = ti.select(is_open, -e0, contact)
                                right = ti.select(is_open, e1, contact)
                                for l in ti.static(range(W)):
                                    E[blk * W + l, s, i] = left[l]
                                    E[blk * W + l, s, n + i] = right[l]
                            if want_states != 0:
                                for j in range(S):
                                    for l in ti.static(range(W)):
                                        X[blk * W + l, s, j] = y[j, l]
                            if want_aero != 0:
                                aero_state(C, blk, y, g, p)
                                a_lo = ti.Vector.zero(fp, W)
                                a_up = ti.Vector.zero(fp, W)
                                a_min = ti.Vector.zero(fp, W)
                                for i in range(n):
                                    L = cst(C, blk, "L", i)
                                    al = L * ti.max(row(g, i), 0.0)
                                    au = L * ti.max(row(g, n + i), 0.0)
                                    pi = row(p, i)
                                    for l in ti.static(range(W)):
                                        A[blk * W + l, s, 2 + i] = al[l]
                                        A[blk * W + l, s, 2 + n + i] = au[l]
                                        A[blk * W + l, s, 2 + 2 * n + i] = pi[l]
                                    a_lo += al
                                    a_up += au
                                    a_min += ti.min(al, au)
                                if ti.static(not seg_aero):
                                    a_min = ti.min(a_lo, a_up)
                                # eq. 2.14
                                flow = a_min * ti.sqrt(2.0 * cst(C, blk, "Ps", 0) / RHO_AIR)
                                for l in ti.static(range(W)):
                                    A[blk * W + l, s, 0] = a_lo[l]
                                    A[blk * W + l, s, 1] = a_up[l]
                                    A[blk * W + l, s, n_aero - 1] = flow[l]
                    if step == step1:
                        break
                    for stage in range(4):  # classic RK4: k_stage at y + c_stage·dt·k_(stage-1)
                        h = ti.select(stage == 0, 0.0, ti.select(stage == 3, dt, half))
                        prev = ti.max(stage - 1, 0) * S
                        for r in range(S):
                            put(ys, r, row(y, r) + h * row(k4, prev + r))
                        rhs(C, blk, ys, k4, stage * S, g, p, fb)
                    bad = ti.Vector.zero(ti.i32, W)
                    for r in range(S):
                        bad |= advance(y, k4, r, sixth, bound)
                    step += 1
                    n_bad = 0
                    for l in ti.static(range(W)):
                        n_bad += bad[l] & alive[l]
                    if n_bad > 0:  # rare: stop the lanes that left the bound
                        for l in ti.static(range(W)):
                            if bad[l] & alive[l]:
                                status[blk, l] = step
                                alive[l] = 0
                                n_alive -= 1
                                for r in range(S):
                                    F[blk, r, l] = y[r, l]
                            if alive[l] == 0:
                                for r in range(S):
                                    y[r, l] = 0.0
                for r in range(S):
                    for l in ti.static(range(W)):
                        Y[blk, r, l] = y[r, l]

    return integrate
