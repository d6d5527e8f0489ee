"""The one-mass model of Flanagan & Landgraf (1968), the first model the thesis reviews (its
section 2.1): one mass per fold (the folds move symmetrically), driven by the glottal pressure,
loaded by the inertance of the vocal tract.

It is a small separate right-hand side, not a preset of the body-cover family: the family has
no flow state, and without one a single mass cannot take energy from a steady flow. Flanagan
and Landgraf's point is exactly that: with the quasi-steady Bernoulli flow alone the pressure
on the mass is the same opening and closing, so the oscillation decays; the inertance of the
air column above the glottis makes the flow lag the area, the pressure on the folds is then
higher while they open than while they close, and above a threshold that net work exceeds the
damping.

Equations (units g, cm, ms; x the lateral displacement of each fold, positive opening):

    m ẍ + r ẋ + k x + Θ(−A) c A / (2 l) = l d P_g
    A  = A0 + 2 l x                                   glottal area (cm²)
    L dU/dt = Ps − k_e ρ U² / (2 A²)   (A > 0)        flow through the glottis (cm³/ms)
    U = 0                               (A ≤ 0)
    P_g = (P_in + P_1) / 2,  P_in = Ps − k_e ρ U² / (2 A²),  P_1 = L dU/dt

L = ρ ℓ_t / A_t is the inertance of the tract (a uniform tube of length ℓ_t and area A_t),
k_e = 1.37 the entrance loss coefficient (vena contracta and Bernoulli), the exit pressure
recovers to the tract's input pressure P_1, and the pressure on the mass is the mean of the
entrance and exit pressures. Then P_g = P_1 = L dU/dt: the folds feel the tract's inertive
back-pressure. Without the tract (`tract_length_cm = 0`) P_g = 0 and nothing drives the mass.

Onset (linear stability about rest, x_e = 0, U_e = A0 v_e, v_e = √(2 Ps / (k_e ρ))): the flow
answers an area change through a first-order lag τ = L A0 / (k_e ρ v_e), and the force
l d L u̇ is in phase with the velocity by the factor 2 l² d L v_e / (1 + ω² τ²): a negative
damping. The model oscillates when it exceeds r:

    r < r_onset = 2 l² d L v_e / (1 + ω² τ²),   ω = √(k / m)

(`onset_damping`). Collisions (c = 3 k, the Ishizaka-Flanagan form) bound the limit cycle.
Values: the Ishizaka-Flanagan lower mass (m 0.125 g, k 0.08 g/ms², thickness d 0.25 cm,
length l 1.4 cm, rest area 0.05 cm²) with its damping ratio ζ = 0.1 (r = 0.02 g/ms), and a
17.5 cm tract of 3 cm² (L = 6.65e-3 g/cm⁴): r_onset = 0.0208 g/ms at Ps = 0.008, so these
values sit 4 % inside the oscillating side.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..errors import ParameterError

RHO = 1.14e-3  # g/cm³, air (docs/model.md, eq. 2.14)
K_ENTRY = 1.37
LEAK_CM2 = 1e-3  # regularizes the flow at closure (_rhs)


@dataclass(frozen=True)
class OneMass:
    """Parameters of the one-mass model (module docstring), g/cm/ms."""

    m: float = 0.125  # g
    k: float = 0.08  # g/ms²
    zeta: float = 0.1  # damping ratio, r = 2 ζ √(m k)
    c_over_k: float = 3.0  # collision spring
    thickness_cm: float = 0.25  # d
    length_cm: float = 1.4  # l
    rest_area_cm2: float = 0.05  # A0
    Ps: float = 0.008  # g/(cm·ms²)
    tract_length_cm: float = 17.5
    tract_area_cm2: float = 3.0

    def __post_init__(self) -> None:
        for name in ("m", "k", "c_over_k", "thickness_cm", "length_cm", "rest_area_cm2",
                     "tract_area_cm2"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ParameterError(f"one-mass: {name} = {v!r} must be a finite number > 0")
        for name in ("zeta", "Ps", "tract_length_cm"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ParameterError(f"one-mass: {name} = {v!r} must be a finite number >= 0")

    @property
    def r(self) -> float:
        """Damping coefficient (g/ms)."""
        return 2.0 * self.zeta * math.sqrt(self.m * self.k)

    @property
    def inertance(self) -> float:
        """L = ρ ℓ_t / A_t (g/cm⁴)."""
        return RHO * self.tract_length_cm / self.tract_area_cm2

    def replace(self, **changes) -> OneMass:
        return replace(self, **changes)


def onset_damping(p: OneMass) -> float:
    """r_onset (g/ms) of the module docstring: the model oscillates from rest when r < it."""
    v_e = math.sqrt(2.0 * p.Ps / (K_ENTRY * RHO))
    L = p.inertance
    if L == 0.0 or v_e == 0.0:
        return 0.0
    tau = L * p.rest_area_cm2 / (K_ENTRY * RHO * v_e)
    omega = math.sqrt(p.k / p.m)
    return 2.0 * p.length_cm**2 * p.thickness_cm * L * v_e / (1.0 + (omega * tau) ** 2)


def _rhs(p: OneMass, y: np.ndarray) -> np.ndarray:
    x, v, U = y
    A = p.rest_area_cm2 + 2.0 * p.length_cm * x
    L = p.inertance
    # The Bernoulli term is singular at closure (the flow cannot stop at once against the
    # tract's inertance): a leak of LEAK_CM2 keeps it finite; closed, the flow relaxes to it.
    A_eff = math.hypot(max(A, 0.0), LEAK_CM2)
    dU = (p.Ps - K_ENTRY * RHO * U * U / (2.0 * A_eff * A_eff)) / L if L > 0.0 else 0.0
    P_g = L * dU if A > 0.0 else 0.0  # (P_in + P_1) / 2 with P_in = P_1 = L dU/dt
    collision = p.c_over_k * p.k * A / (2.0 * p.length_cm) if A < 0.0 else 0.0
    a = (p.length_cm * p.thickness_cm * P_g - p.r * v - p.k * x - collision) / p.m
    return np.array([v, a, dU])


@dataclass(frozen=True)
class OneMassResult:
    time_ms: np.ndarray
    x_cm: np.ndarray  # displacement of each fold
    area_cm2: np.ndarray  # glottal area, max(A, 0)
    flow: np.ndarray  # U (cm³/ms)


def simulate_one_mass(p: OneMass, duration_ms: float = 280.0, fs_hz: float = 20000.0,
                      x0_cm: float = 0.005, rtol: float = 1e-7) -> OneMassResult:
    """Integrate from x = x0_cm at rest with the flow at its steady value for that area (rest
    itself is an equilibrium: a start off it is needed to see whether it is stable).

    LSODA (scipy): it switches to a stiff method near closure, where the flow's time constant
    shrinks with the area (agrees with Radau to the tolerance, several times faster)."""
    from scipy.integrate import solve_ivp

    if not (math.isfinite(duration_ms) and duration_ms > 0):
        raise ParameterError(f"one-mass: duration_ms = {duration_ms!r} must be > 0")
    n = int(round(duration_ms * fs_hz / 1000.0))
    t = np.arange(n) * (1000.0 / fs_hz)
    A0 = p.rest_area_cm2 + 2.0 * p.length_cm * x0_cm
    U0 = max(A0, 0.0) * math.sqrt(2.0 * p.Ps / (K_ENTRY * RHO))
    sol = solve_ivp(lambda _t, y: _rhs(p, y), (0.0, t[-1]), [x0_cm, 0.0, U0], method="LSODA",
                    t_eval=t, rtol=rtol, atol=1e-12, max_step=0.05)
    if not sol.success:
        raise ParameterError(f"one-mass: integration failed: {sol.message}")
    x, _, U = sol.y
    area = np.maximum(p.rest_area_cm2 + 2.0 * p.length_cm * x, 0.0)
    return OneMassResult(time_ms=t, x_cm=x, area_cm2=area, flow=U)
