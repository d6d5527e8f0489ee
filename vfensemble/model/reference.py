"""An independent plain-numpy implementation of the body-cover equations (docs/model.md §1).

Clarity over speed: the same right-hand side as the Taichi kernel, written on (fold, layer,
segment) arrays, for tests (Taichi vs numpy RK4, vs scipy solve_ivp) and for the scipy
baseline of `vfensemble bench`. The state vector uses the kernel's layout
(`kernels.StateLayout`): per fold [x_lo_1..n, x_up_1..n, x_B], then the velocities.
"""

from __future__ import annotations

import numpy as np

from .params import ParameterSet

RHO_AIR = 1.14e-3  # g/cm^3 (thesis eq. 2.14)


def _pressure(a_lo: float, a_up: float, ps: float) -> float:
    """The four pressure cases of docs/model.md, eqs. 3.6-3.8."""
    if a_lo <= 0.0:
        return 0.0  # lower layer closed
    if a_up <= 0.0:
        return ps  # upper closed, lower open
    if a_up < a_lo:
        return ps * (1.0 - (a_up / a_lo) ** 2)  # convergent
    return 0.0  # divergent: the jet separates


class Reference:
    """Right-hand side, observation and RK4 for one parameter set."""

    def __init__(self, ps: ParameterSet) -> None:
        self.ps = ps
        self.n = ps.n
        self.b_open, self.b_closed, self.b_body = ps.b_open, ps.b_closed, ps.b_body

    def unpack(self, y: np.ndarray):
        n = self.n
        per = 2 * n + 1
        pos, vel = y[: 2 * per].reshape(2, per), y[2 * per:].reshape(2, per)
        x = pos[:, : 2 * n].reshape(2, 2, n)
        v = vel[:, : 2 * n].reshape(2, 2, n)
        if self.ps.body == "moving":
            xb, vb = pos[:, 2 * n], vel[:, 2 * n]
        else:
            xb, vb = np.zeros(2), np.zeros(2)
        return x, v, xb, vb

    def gaps(self, x: np.ndarray) -> np.ndarray:
        """g_βi = (x^R + d^R) + (x^L + d^L), shape (layer, segment)."""
        e = x + self.ps.d
        return e[0] + e[1]

    def pressures(self, g: np.ndarray) -> np.ndarray:
        ps, L = self.ps, self.ps.L
        a = L[None, :] * np.maximum(g, 0.0)
        if ps.aero == "segment":
            return np.array([_pressure(a[0, i], a[1, i], ps.Ps) for i in range(self.n)])
        return np.full(self.n, _pressure(a[0].sum(), a[1].sum(), ps.Ps))

    def rhs(self, t: float, y: np.ndarray) -> np.ndarray:
        ps = self.ps
        n = self.n
        x, v, xb, vb = self.unpack(y)
        g = self.gaps(x)
        p = self.pressures(g)
        closed = (g <= 0.0)[None]  # ζ switch per mass (eqs. 4.2-4.4)
        b = np.where(closed, self.b_closed, self.b_open)
        rel_x = x - xb[:, None, None]
        rel_v = v - vb[:, None, None]
        force = -b * rel_v - ps.k * rel_x
        # Longitudinal chain: κ_j ties segment j-1 to j, anchors x_0 = x_{n+1} = 0.
        padded = np.concatenate([np.zeros((2, 2, 1)), x, np.zeros((2, 2, 1))], axis=2)
        force -= ps.kappa[:, :, :n] * (x - padded[:, :, :n])
        force -= ps.kappa[:, :, 1:] * (x - padded[:, :, 2:])
        force -= ps.kappa_s[:, None, :] * (x - x[:, ::-1, :])  # lower-upper coupling
        force -= np.where(g < 0.0, ps.c * g[None], 0.0)  # collision pushes apart
        force[:, 0, :] += ps.L * ps.w * p[None, :]  # only lower masses are driven
        acc = force / ps.m
        body_acc = np.zeros(2)
        if ps.body == "moving":
            reaction = (b * rel_v + ps.k * rel_x).sum(axis=(1, 2))
            body_acc = (reaction - self.b_body * vb - ps.k_body * xb) / ps.m_body
        per = 2 * n + 1
        dpos = np.zeros((2, per))
        dvel = np.zeros((2, per))
        dpos[:, : 2 * n] = v.reshape(2, 2 * n)
        dvel[:, : 2 * n] = acc.reshape(2, 2 * n)
        if ps.body == "moving":
            dpos[:, 2 * n] = vb
            dvel[:, 2 * n] = body_acc
        return np.concatenate([dpos.ravel(), dvel.ravel()])

    def observe(self, y: np.ndarray) -> np.ndarray:
        """The 2n camera signals of docs/model.md §2: left segments, then right."""
        x, _, _, _ = self.unpack(y)
        e = (x + self.ps.d).min(axis=1)  # (fold, segment): edge nearest the axis
        open_ = e[0] + e[1] > 0.0
        contact = 0.5 * (e[1] - e[0])
        left = np.where(open_, -e[0], contact)
        right = np.where(open_, e[1], contact)
        return np.concatenate([left, right])

    def energy(self, y: np.ndarray) -> float:
        """Mechanical energy (g cm^2/ms^2) of the springs and masses, collisions excluded."""
        ps, n = self.ps, self.n
        x, v, xb, vb = self.unpack(y)
        kin = 0.5 * (ps.m * v**2).sum()
        pot = 0.5 * (ps.k * (x - xb[:, None, None]) ** 2).sum()
        padded = np.concatenate([np.zeros((2, 2, 1)), x, np.zeros((2, 2, 1))], axis=2)
        pot += 0.5 * (ps.kappa * np.diff(padded, axis=2) ** 2).sum()
        pot += 0.5 * (ps.kappa_s * (x[:, 0] - x[:, 1]) ** 2).sum()
        if ps.body == "moving":
            kin += 0.5 * (ps.m_body * vb**2).sum()
            pot += 0.5 * (ps.k_body * xb**2).sum()
        del n
        return float(kin + pot)

    def rk4(self, y0: np.ndarray, dt_ms: float, n_steps: int, decim: int = 1) -> np.ndarray:
        """Classic fixed-step RK4; returns the states at every `decim`-th step (t = k·dt)."""
        y = np.array(y0, dtype=np.float64)
        out = [y.copy()]
        f = self.rhs
        for step in range(1, n_steps + 1):
            k1 = f(0.0, y)
            k2 = f(0.0, y + 0.5 * dt_ms * k1)
            k3 = f(0.0, y + 0.5 * dt_ms * k2)
            k4 = f(0.0, y + dt_ms * k3)
            y = y + dt_ms / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            if step % decim == 0:
                out.append(y.copy())
        return np.array(out)
