"""Which reading of the thesis reproduces its Fig. 3.4?

Fig. 3.4 plots the nominal set (thesis eq. 3.10) over 30 ms from the thesis' initial condition
(every cover mass at 0.1 cm, the body at 0, at rest): one fold, per segment the lower and
upper cover masses, and the body. Read off the figure: sustained oscillation within a few
cycles, lower masses leading the upper ones; ventral covers between about -0.05 and 0.15 cm,
medial between -0.05 and 0.2 cm, dorsal between 0 and 0.15 cm, the body between 0.285 and
0.32 cm.

Candidate readings, every combination of:
- aero: `global` (docs/model.md default) or `segment` (thesis eqs. 3.6-3.8 per segment);
- ζ2 (body damping ratio): 0.2 (the printed b_B = 0.0283) or 0.4 (eq. 4.4 as printed);
- cover damping: the printed b (ζ ≈ 0.4, no switch) or ζ_open 0.4 / ζ_closed 0.8 in contact
  (the switch of eqs. 4.2-4.4 with Appendix A's typical closed value);
- positions plotted: the displacements x (docs/model.md's state) or absolute positions, covers at
  x + d (their rest distance from the glottal axis) and the body at x_B + D_B.

D_B is no quantity of the model: the thesis gives the body no rest position. The absolute
reading takes the D_B that centres the figure's body trace (`BODY_OFFSET_CM`); what it tests
is then the body's swing (the figure's 0.035 cm), not its level. A rest position of the body
spring inside the equations (k_B (x_B - D_B)) would carry the covers along (they hang on the
body through k), opening the glottis by D_B: with D_B ≈ 0.3 cm no contact, no oscillation,
and covers near 0.3 cm, which the figure's cover ranges rule out; it is not a candidate.

Score of a reading: per panel, the largest distance of the simulated range's ends from the
figure's, relative to the figure's range width (0.2 = 20 %); the regime over the last 256 ms
of a 280 ms run; whether each lower mass leads its upper mass (the lag of the best
cross-correlation over the last 10 ms of the 30 ms, positive when the upper mass follows).

Usage: python benchmarks/fig_3_4.py [--json benchmarks/results/fig_3_4.json]
"""

from __future__ import annotations

import argparse
import itertools
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from vfensemble.analysis.regimes import classify_regimes
from vfensemble.kernels import StateLayout
from vfensemble.model.params import ParameterSet, nominal
from vfensemble.run.simulate import simulate

FIGURE_CM = {"ventral": (-0.05, 0.15), "medial": (-0.05, 0.20), "dorsal": (0.0, 0.15),
             "body": (0.285, 0.32)}
SEGMENTS = ("ventral", "medial", "dorsal")
BODY_OFFSET_CM = 0.3
FS_HZ = 20000.0
DURATION_MS = 30.0


@dataclass(frozen=True)
class Reading:
    aero: str
    zeta_body: float
    zeta_closed: float | None  # None: the printed b, no switch
    positions: str  # "displacement" | "absolute"

    @property
    def name(self) -> str:
        damping = "printed b" if self.zeta_closed is None else f"ζ_closed {self.zeta_closed:g}"
        return f"{self.aero}, ζ2 {self.zeta_body:g}, {damping}, {self.positions}"

    def params(self) -> ParameterSet:
        ps = nominal(aero=self.aero)
        ps = ps.replace(zeta_body=np.full(2, self.zeta_body))
        if self.zeta_closed is not None:
            ps = ps.replace(zeta_open=np.full_like(ps.zeta_open, 0.4),
                            zeta_closed=np.full_like(ps.zeta_closed, self.zeta_closed))
        return ps


READINGS = [Reading(a, zb, zc, pos) for a, zb, zc, pos in itertools.product(
    ("global", "segment"), (0.2, 0.4), (None, 0.8), ("displacement", "absolute"))]


def trace_ranges(ps: ParameterSet, positions: str) -> tuple[dict[str, tuple[float, float]],
                                                            list[int]]:
    """Per panel (segment covers, body) the [min, max] over 30 ms in the plotted coordinate,
    and per segment the lag (samples at 20 kHz) of the upper mass behind the lower one."""
    res = simulate([ps], duration_ms=DURATION_MS, fs_hz=FS_HZ, states=True, progress=False)
    st = res.states[0]
    sl = StateLayout(ps.n)
    fold = 0  # left; the set is symmetric
    ranges: dict[str, tuple[float, float]] = {}
    lags = []
    for i, seg in enumerate(SEGMENTS):
        traces = []
        for layer in (0, 1):
            x = st[:, sl.pos(fold, layer, i)]
            traces.append(x + (ps.d[fold, layer, i] if positions == "absolute" else 0.0))
        both = np.concatenate(traces)
        ranges[seg] = (float(both.min()), float(both.max()))
        lo, up = (t[-200:] - t[-200:].mean() for t in traces)
        cand = np.arange(-20, 21)  # ±1 ms, under half a period
        corr = [np.dot(lo[25:-25], np.roll(up, -lag)[25:-25]) for lag in cand]
        lags.append(int(cand[int(np.argmax(corr))]))
    body = st[:, sl.body(fold)] + (BODY_OFFSET_CM if positions == "absolute" else 0.0)
    ranges["body"] = (float(body.min()), float(body.max()))
    return ranges, lags


def range_error(sim: tuple[float, float], fig: tuple[float, float]) -> float:
    """Largest distance of the simulated range's ends from the figure's, per figure width."""
    return max(abs(sim[0] - fig[0]), abs(sim[1] - fig[1])) / (fig[1] - fig[0])


def regime_of(ps: ParameterSet) -> str:
    res = simulate([ps], duration_ms=280.0, progress=False)
    reg = classify_regimes(res.edges[:, -512:], 2000.0, res.diverged)
    return str(reg.regime[0])


def study() -> list[dict]:
    rows = []
    regimes: dict[tuple, str] = {}
    for r in READINGS:
        ps = r.params()
        key = (r.aero, r.zeta_body, r.zeta_closed)
        if key not in regimes:
            regimes[key] = regime_of(ps)
        ranges, lags = trace_ranges(ps, r.positions)
        errors = {p: range_error(ranges[p], FIGURE_CM[p]) for p in FIGURE_CM}
        body_swing = ranges["body"][1] - ranges["body"][0]
        rows.append({"reading": r.name, **asdict(r), "regime": regimes[key],
                     "ranges_cm": ranges, "range_error": errors,
                     "worst_cover_error": max(errors[s] for s in SEGMENTS),
                     "body_swing_cm": body_swing, "upper_lag_samples": lags,
                     "lower_leads": all(lag > 0 for lag in lags)})
    return rows


def table(rows: list[dict]) -> str:
    fig = FIGURE_CM
    out = ["| reading | regime (280 ms) | ventral (cm) | medial (cm) | dorsal (cm) | body (cm) "
           "| worst cover error | lower leads |", "|---|---|---|---|---|---|---|---|",
           f"| **Fig. 3.4** | sustained | {fig['ventral'][0]:g} … {fig['ventral'][1]:g} | "
           f"{fig['medial'][0]:g} … {fig['medial'][1]:g} | {fig['dorsal'][0]:g} … "
           f"{fig['dorsal'][1]:g} | {fig['body'][0]:g} … {fig['body'][1]:g} | | yes |"]
    for r in sorted(rows, key=lambda r: r["worst_cover_error"]):
        rg = r["ranges_cm"]
        cells = [f"{rg[p][0]:.3f} … {rg[p][1]:.3f}" for p in (*SEGMENTS, "body")]
        out.append(f"| {r['reading']} | {r['regime']} | " + " | ".join(cells)
                   + f" | {100 * r['worst_cover_error']:.0f} % | "
                   f"{'yes' if r['lower_leads'] else 'no'} |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    rows = study()
    print(table(rows))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
