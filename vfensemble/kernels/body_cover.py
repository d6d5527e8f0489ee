"""The Taichi ensemble integrator of the segmented body-cover family (MODEL.md section 1).

One kernel launch integrates every member with fixed-step classic RK4 (t = k·dt) and
writes decimated outputs. One kernel is compiled per (n, body, aero) and reused for any
ensemble size and duration: every per-member quantity travels as an ndarray argument.

State layout of one member, per fold f (0 = left, 1 = right), S = 4 (2n + 1) values:
positions `[f*(2n+1) + l*n + i]` for layer l (0 lower, 1 upper) and segment i, the body at
`f*(2n+1) + 2n`; velocities follow at offset 2 (2n + 1). Constants per member are the
parameter vector of `params.layout(n)` with the damping ratios already turned into damping
coefficients (b = 2ζ√(mk), thesis eqs. 4.2-4.4) by `constants()`.
"""


import warnings
from dataclasses import dataclass
from functools import cache

import numpy as np

from ..params import FIELD_NAMES, field_shape, layout
from .backend import init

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


def constants(values: np.ndarray, n: int) -> np.ndarray:
    """Per-member kernel constants: the parameter matrix with ζ turned into b (g/ms)."""
    lay = layout(n)
    c = np.array(values, dtype=np.float64, copy=True)
    m, k = c[:, lay.slices["m"]], c[:, lay.slices["k"]]
    root = np.sqrt(m * k)
    c[:, lay.slices["zeta_open"]] *= 2.0 * root
    c[:, lay.slices["zeta_closed"]] *= 2.0 * root
    c[:, lay.slices["zeta_body"]] *= 2.0 * np.sqrt(c[:, lay.slices["m_body"]]
                                                  * c[:, lay.slices["k_body"]])
    return c


def _offsets(n: int) -> dict[str, int]:
    return {k: layout(n).slices[k].start for k in FIELD_NAMES}


@cache
def build(n: int, body: str, aero: str):
    """Compile (lazily, on first call) the integrator for one (n, body, aero)."""
    ti = init()
    sl = StateLayout(n)
    S, V = sl.size, sl.n_pos
    off = _offsets(n)
    moving = body == "moving"
    seg_aero = aero == "segment"
    n_aero = len(aero_names(n))
    # Flat offsets inside the constants row, resolved at compile time.
    o_m, o_k, o_ks, o_kap = off["m"], off["k"], off["kappa_s"], off["kappa"]
    o_c, o_d, o_bo, o_bc = off["c"], off["d"], off["zeta_open"], off["zeta_closed"]
    o_mb, o_kb, o_bb = off["m_body"], off["k_body"], off["zeta_body"]
    o_L, o_w, o_ps = off["L"], off["w"], off["Ps"]
    assert field_shape("kappa", n) == (2, 2, n + 1)

    def fls(f, l, i):  # flat index of (fold, layer, segment)
        return (f * 2 + l) * n + i

    def flj(f, l, j):
        return (f * 2 + l) * (n + 1) + j

    @ti.func
    def pressure(a_lo, a_up, ps):
        """Thesis eqs. 3.6-3.8: the four cases of MODEL.md (Aerodynamics)."""
        p = 0.0
        if a_lo > 0.0:
            if a_up <= 0.0:
                p = ps  # upper layer closed, lower open
            elif a_up < a_lo:
                r = a_up / a_lo
                p = ps * (1.0 - r * r)  # convergent
            # divergent (a_up >= a_lo): the jet separates, p = 0
        return p

    @ti.func
    def gaps(C: ti.template(), mbr, y):
        """g_βi = (x^R + d^R) + (x^L + d^L) for every layer and segment (eq. 3.1)."""
        g = ti.Vector.zero(ti.f64, 2 * n)
        for l in ti.static(range(2)):
            for i in ti.static(range(n)):
                g[l * n + i] = (y[sl.pos(1, l, i)] + C[mbr, o_d + fls(1, l, i)]
                                + y[sl.pos(0, l, i)] + C[mbr, o_d + fls(0, l, i)])
        return g

    @ti.func
    def pressures(C: ti.template(), mbr, g):
        ps = C[mbr, o_ps]
        p = ti.Vector.zero(ti.f64, n)
        if ti.static(seg_aero):
            for i in ti.static(range(n)):
                L = C[mbr, o_L + i]
                p[i] = pressure(L * ti.max(g[i], 0.0), L * ti.max(g[n + i], 0.0), ps)
        else:
            a_lo = 0.0
            a_up = 0.0
            for i in ti.static(range(n)):
                L = C[mbr, o_L + i]
                a_lo += L * ti.max(g[i], 0.0)
                a_up += L * ti.max(g[n + i], 0.0)
            pg = pressure(a_lo, a_up, ps)
            for i in ti.static(range(n)):
                p[i] = pg
        return p

    @ti.func
    def rhs(C: ti.template(), mbr, y):
        """Equations of motion of MODEL.md section 1 (thesis eqs. 3.1-3.5)."""
        dy = ti.Vector.zero(ti.f64, S)
        g = gaps(C, mbr, y)
        p = pressures(C, mbr, g)
        for f in ti.static(range(2)):
            xb = 0.0
            vb = 0.0
            if ti.static(moving):
                xb = y[sl.body(f)]
                vb = y[V + sl.body(f)]
            fb = 0.0  # reaction of the cover on the body
            for l in ti.static(range(2)):
                for i in ti.static(range(n)):
                    q = sl.pos(f, l, i)
                    x = y[q]
                    v = y[V + q]
                    gi = g[l * n + i]
                    b = C[mbr, o_bo + fls(f, l, i)]
                    if gi <= 0.0:  # ζ switches per mass while its segment is closed
                        b = C[mbr, o_bc + fls(f, l, i)]
                    k = C[mbr, o_k + fls(f, l, i)]
                    force = -b * (v - vb) - k * (x - xb)
                    x_prev = 0.0  # cartilage anchor
                    if ti.static(i > 0):
                        x_prev = y[sl.pos(f, l, i - 1)]
                    x_next = 0.0
                    if ti.static(i < n - 1):
                        x_next = y[sl.pos(f, l, i + 1)]
                    force -= C[mbr, o_kap + flj(f, l, i)] * (x - x_prev)
                    force -= C[mbr, o_kap + flj(f, l, i + 1)] * (x - x_next)
                    force -= C[mbr, o_ks + f * n + i] * (x - y[sl.pos(f, 1 - l, i)])
                    if gi < 0.0:  # collision spring pushes both folds apart
                        force -= C[mbr, o_c + fls(f, l, i)] * gi
                    if ti.static(l == 0):  # only lower masses are driven
                        force += C[mbr, o_L + i] * C[mbr, o_w + i] * p[i]
                    dy[q] = v
                    dy[V + q] = force / C[mbr, o_m + fls(f, l, i)]
                    fb += b * (v - vb) + k * (x - xb)
            if ti.static(moving):
                qb = sl.body(f)
                fb -= C[mbr, o_bb + f] * vb + C[mbr, o_kb + f] * xb
                dy[qb] = vb
                dy[V + qb] = fb / C[mbr, o_mb + f]
        return dy

    @ti.func
    def observe(C: ti.template(), mbr, y, E: ti.template(), s):
        """What the camera sees (MODEL.md section 2): the edge nearest the axis."""
        for i in ti.static(range(n)):
            e = ti.Vector([0.0, 0.0])
            for f in ti.static(range(2)):
                e[f] = ti.min(y[sl.pos(f, 0, i)] + C[mbr, o_d + fls(f, 0, i)],
                              y[sl.pos(f, 1, i)] + C[mbr, o_d + fls(f, 1, i)])
            if e[0] + e[1] > 0.0:
                E[mbr, s, i] = -e[0]
                E[mbr, s, n + i] = e[1]
            else:
                contact = 0.5 * (e[1] - e[0])
                E[mbr, s, i] = contact
                E[mbr, s, n + i] = contact

    @ti.func
    def record_aero(C: ti.template(), mbr, y, A: ti.template(), s):
        g = gaps(C, mbr, y)
        p = pressures(C, mbr, g)
        a_lo = 0.0
        a_up = 0.0
        a_min = 0.0
        for i in ti.static(range(n)):
            L = C[mbr, o_L + i]
            al = L * ti.max(g[i], 0.0)
            au = L * ti.max(g[n + i], 0.0)
            A[mbr, s, 2 + i] = al
            A[mbr, s, 2 + n + i] = au
            A[mbr, s, 2 + 2 * n + i] = p[i]
            a_lo += al
            a_up += au
            a_min += ti.min(al, au)
        A[mbr, s, 0] = a_lo
        A[mbr, s, 1] = a_up
        if ti.static(not seg_aero):
            a_min = ti.min(a_lo, a_up)
        A[mbr, s, n_aero - 1] = a_min * ti.sqrt(2.0 * C[mbr, o_ps] / RHO_AIR)  # eq. 2.14

    @ti.kernel
    def integrate(C: ti.types.ndarray(dtype=ti.f64, ndim=2),
                  Y: ti.types.ndarray(dtype=ti.f64, ndim=2),
                  E: ti.types.ndarray(dtype=ti.f64, ndim=3),
                  X: ti.types.ndarray(dtype=ti.f64, ndim=3),
                  A: ti.types.ndarray(dtype=ti.f64, ndim=3),
                  status: ti.types.ndarray(dtype=ti.i32, ndim=1),
                  n_steps: ti.i32, decim: ti.i32, dt: ti.f64, bound: ti.f64,
                  want_states: ti.i32, want_aero: ti.i32):
        """Advance every member n_steps RK4 steps from its state Y (updated in place).

        Output sample s is the state after s·decim steps (s = 0 is the initial state).
        status[mbr] = -1 while healthy, else the step at which the state turned
        non-finite or left |x| <= bound (cm); such a member stops, NaN outputs follow.
        """
        for mbr in range(C.shape[0]):
            y = ti.Vector.zero(ti.f64, S)
            for j in ti.static(range(S)):
                y[j] = Y[mbr, j]
            n_out = E.shape[1]
            half = 0.5 * dt
            sixth = dt / 6.0
            dead_at = -1
            for step in range(n_steps + 1):
                if step % decim == 0:
                    s = step // decim
                    if s < n_out:
                        observe(C, mbr, y, E, s)
                        if want_states != 0:
                            for j in ti.static(range(S)):
                                X[mbr, s, j] = y[j]
                        if want_aero != 0:
                            record_aero(C, mbr, y, A, s)
                if step == n_steps:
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
                    dead_at = step + 1
                    break
            status[mbr] = dead_at
            for j in ti.static(range(S)):
                Y[mbr, j] = y[j]
            if dead_at >= 0:
                first = (dead_at + decim - 1) // decim
                for s in range(first, n_out):
                    for i in ti.static(range(2 * n)):
                        E[mbr, s, i] = ti.math.nan
                    if want_states != 0:
                        for j in ti.static(range(S)):
                            X[mbr, s, j] = ti.math.nan
                    if want_aero != 0:
                        for j in ti.static(range(n_aero)):
                            A[mbr, s, j] = ti.math.nan

    return integrate
