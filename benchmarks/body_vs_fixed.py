"""The thesis' claim against a model without the body.

Wei (2012) concludes that the seven-mass model matches the recordings "while outperforming an
existing model that neglects the mass and stiffness of the vocal fold body tissue" (the
multi-mass model of Wurzbacher et al. 2006: the same cover, the body fixed). This script tunes
the same waveforms twice at the same member budget and seed, from the nominal set with the
body moving and from the same set with the body fixed (`--body fixed`, the multi-mass model),
by the global search, and reports per waveform the best misfit J and the thesis' error
variables (f~, max|h~|, max|A~|) of the final report, over several seeds and budgets.

Waveforms, three kinds:
- `twin`: the twins of the 14 Wei subjects, made by the moving-body model (circular: the
  moving model contains the generating set);
- `fixed_twin`: the fixed-body twins (`vfensemble/data/synthetic/fixed_body/`, made by the
  model with the body fixed, `twins.generate_fixed_body`): circular the other way;
- `clip`: the five real BAGLS clips (extracted here at an assumed glottal length,
  `GLOTTAL_LENGTH_CM`).

Runs are appended to the JSON lines file one (waveform, budget, seed) at a time, both bodies
in one record; a run already in the file is skipped, so an interrupted run resumes. Runs go
in order of what the comparison needs most: fixed-body twins and clips at every budget
first, then the moving-body twins. `--table` prints the summary of the file and runs nothing.

Usage: python benchmarks/body_vs_fixed.py [--budgets 1000,3000] [--seeds 0,1,2]
       [--twins H1,...] [--fixed-twins H1,...] [--clips clip0,...]
       [--json benchmarks/results/body_vs_fixed.jsonl] [--table]

The shipped results: `--twins "" --budgets 1000 --seeds 0,1,2`, `--twins "" --budgets 3000
--seeds 0,1`, then `--fixed-twins "" --clips "" --budgets 1000 --seeds 0,1,2` (about 75 min
on 2 shared cores).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
CLIPS = ("clip0", "clip40", "clip57", "clip109", "clip359")
TWINS = ("H1", "H2", "H3", "H4", "N1", "N2", "N3", "N4", "P1", "P2", "U1", "U2", "U3", "U4")
KINDS = ("twin", "fixed_twin", "clip")
GLOTTAL_LENGTH_CM = 1.6  # assumed: BAGLS gives no calibration (an adult's membranous length)
ERRORS = ("f_err_hz", "h_err_max_cm", "A_err_max_cm")


def tune_both(wf, budget: int, seed: int) -> dict:
    """Global search from the nominal set with the body moving and with it fixed:
    body -> the final report's J, error variables and wall time (s)."""
    from vfensemble import tune
    from vfensemble.model.params import nominal

    out = {}
    for body in ("moving", "fixed"):
        t0 = time.perf_counter()
        res = tune(wf, nominal(body=body), method="global", budget=budget, seed=seed)
        f = res.report["final"]
        out[body] = {"J": f["objective"], **{k: f[k] for k in ERRORS},
                     "reached_tolerances": f["reached_tolerances"],
                     "wall_s": round(time.perf_counter() - t0, 1)}
    return out


def clip_waveform(name: str, tmp: Path):
    """Extract a shipped clip with the CLI (its default segmenter) in cm."""
    from vfensemble.waveform import read_waveform

    out = tmp / name
    if not (out / "waveforms.csv").exists():
        subprocess.run([sys.executable, "-m", "vfensemble", "extract",
                        str(ROOT / "datasets" / "bagls" / f"{name}.mp4"), "--out", str(out),
                        "--glottal-length-cm", str(GLOTTAL_LENGTH_CM)],
                       check=True, capture_output=True, text=True)
    return read_waveform(out / "waveforms.csv")


def waveform(kind: str, name: str, tmp: Path):
    from vfensemble.tuning.twins import FIXED_BODY_DIR, SYNTHETIC_DIR
    from vfensemble.waveform import read_waveform

    if kind == "clip":
        return clip_waveform(name, tmp)
    return read_waveform((SYNTHETIC_DIR if kind == "twin" else FIXED_BODY_DIR) / f"{name}.csv")


def run_one(kind: str, name: str, budget: int, seed: int, tmp: Path) -> dict:
    """One record: both bodies on one waveform at one budget and seed; a waveform the chain
    cannot tune (a clip too short) is a record with `error`, not a crash."""
    rec = {"waveform": name, "kind": kind, "budget": budget, "seed": seed}
    try:
        return {**rec, **tune_both(waveform(kind, name, tmp), budget, seed)}
    except Exception as exc:
        return {**rec, "error": str(exc).splitlines()[-1].replace(f"{tmp}/", "")}


def truth_j(kind: str, name: str) -> float:
    """J of a twin's generating set, judged as the final report judges a tuned set (fine
    lengths, default tolerances and time weight): the floor the 1 px camera noise and the
    twins' finer RK4 step leave; NaN for a clip."""
    from vfensemble.model.ensemble import Ensemble
    from vfensemble.model.params import subject
    from vfensemble.tuning.objective import FINE, Objective, Tolerances, Tracker
    from vfensemble.tuning.twins import fixed_body_set

    if kind == "clip":
        return float("nan")
    truth = subject(name) if kind == "twin" else fixed_body_set(name)
    obj = Objective(waveform(kind, name, Path()), FINE, Tolerances(), Tracker())
    return float(obj(Ensemble.from_sets([truth]), "truth").objective[0])


def jobs(budgets: list[int], seeds: list[int], names: dict[str, list[str]]) -> list[tuple]:
    """(kind, name, budget, seed) in the order the comparison needs them (module docstring)."""
    out = []
    for group in (("fixed_twin", "clip"), ("twin",)):
        for budget in budgets:
            for seed in seeds:
                out += [(k, n, budget, seed) for k in group for n in names[k]]
    return out


def read_records(path: Path) -> list[dict]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _span(vals: list[float], fmt: str) -> str:
    v = np.array(vals, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return "nan"
    if v.size == 1:
        return format(v[0], fmt)
    return f"{format(np.median(v), fmt)} [{format(v.min(), fmt)}, {format(v.max(), fmt)}]"


def _med(vals: list[float], fmt: str) -> str:
    v = np.array(vals, dtype=float)
    v = v[np.isfinite(v)]
    return format(float(np.median(v)), fmt) if v.size else "nan"


def summary(records: list[dict]) -> list[dict]:
    """Per (kind, waveform, budget): the seeds, J per body (list), error variables per body
    (list, |f~| for f~), and how many seeds the moving body has the lower J."""
    groups: dict[tuple, list[dict]] = {}
    for r in records:
        groups.setdefault((r["kind"], r["waveform"], r["budget"]), []).append(r)
    out = []
    for (kind, name, budget), rs in groups.items():
        ok = [r for r in rs if "error" not in r]
        row = {"kind": kind, "waveform": name, "budget": budget,
               "seeds": sorted(r["seed"] for r in rs), "error": rs[0].get("error")}
        for body in ("moving", "fixed"):
            row[body] = {"J": [r[body]["J"] for r in ok],
                         **{k: [abs(r[body][k]) for r in ok] for k in ERRORS}}
        row["moving_lower"] = sum(r["moving"]["J"] < r["fixed"]["J"] for r in ok)
        out.append(row)
    order = {k: i for i, k in enumerate(KINDS)}
    names = {n: i for i, n in enumerate(TWINS + CLIPS)}
    out.sort(key=lambda r: (order[r["kind"]], names.get(r["waveform"], 99), r["budget"]))
    return out


def table(records: list[dict], truth: dict[tuple, float] | None = None) -> str:
    """The markdown table of `summary`: medians [min, max] over the seeds; `truth`:
    (kind, waveform) -> J of the generating set (`truth_j`), a column when given."""
    truth = truth or {}
    lines = ["| waveform | budget | seeds | J truth | J moving | J fixed | moving lower J | "
             "\\|f~\\| (Hz) moving / fixed | max\\|h~\\| (cm) moving / fixed | "
             "max\\|A~\\| (cm) moving / fixed |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in summary(records):
        label = f"{r['waveform']} ({r['kind'].replace('_', ' ')})"
        tj = _med([truth.get((r["kind"], r["waveform"]), float("nan"))], ".3g")
        tj = "-" if tj == "nan" else tj
        if not r["moving"]["J"]:
            lines.append(f"| {label} | {r['budget']} | {len(r['seeds'])} | {tj} | - | - | - | "
                         f"{r['error']} | | |")
            continue
        m, f = r["moving"], r["fixed"]
        lines.append(
            f"| {label} | {r['budget']} | {len(r['seeds'])} | {tj} | {_span(m['J'], '.3g')} | "
            f"{_span(f['J'], '.3g')} | {r['moving_lower']}/{len(m['J'])} | "
            f"{_med(m['f_err_hz'], '.2g')} / {_med(f['f_err_hz'], '.2g')} | "
            f"{_med(m['h_err_max_cm'], '.4f')} / {_med(f['h_err_max_cm'], '.4f')} | "
            f"{_med(m['A_err_max_cm'], '.4f')} / {_med(f['A_err_max_cm'], '.4f')} |")
    return "\n".join(lines)


def totals(records: list[dict]) -> str:
    """Per (kind, budget), over every (waveform, seed) run both bodies finished: in how many
    the moving body has the lower J, the two-sided sign test's p of that count (no
    difference: each body lower with probability 1/2), and the median of J moving / J fixed."""
    from scipy.stats import binomtest

    lines = ["| waveforms | budget | runs | moving lower J | sign test p | "
             "median J moving / J fixed |", "|---|---|---|---|---|---|"]
    order = {k: i for i, k in enumerate(KINDS)}
    keys = sorted({(r["kind"], r["budget"]) for r in records if "error" not in r},
                  key=lambda kb: (order[kb[0]], kb[1]))
    for kind, budget in keys:
        rs = [r for r in records if (r["kind"], r["budget"]) == (kind, budget)
              and "error" not in r]
        lower = sum(r["moving"]["J"] < r["fixed"]["J"] for r in rs)
        ratio = np.median([r["moving"]["J"] / r["fixed"]["J"] for r in rs])
        p = binomtest(lower, len(rs)).pvalue
        lines.append(f"| {kind.replace('_', ' ')}s | {budget} | {len(rs)} | {lower} | "
                     f"{p:.2g} | {ratio:.3g} |")
    return "\n".join(lines)


def main() -> None:
    from vfensemble.tuning.twins import FIXED_BODY_DIR

    shipped_fixed = ",".join(n for n in TWINS if (FIXED_BODY_DIR / f"{n}.csv").exists())
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--budgets", default="1000,3000")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--twins", default=",".join(TWINS))
    ap.add_argument("--fixed-twins", default=shipped_fixed)
    ap.add_argument("--clips", default=",".join(CLIPS))
    ap.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "results"
                    / "body_vs_fixed.jsonl")
    ap.add_argument("--table", action="store_true", help="print the file's summary only")
    args = ap.parse_args()

    def split(s: str) -> list[str]:
        return [x for x in s.split(",") if x]

    if not args.table:
        names = {"twin": split(args.twins), "fixed_twin": split(args.fixed_twins),
                 "clip": split(args.clips)}
        done = {(r["kind"], r["waveform"], r["budget"], r["seed"])
                for r in read_records(args.json)}
        todo = [j for j in jobs([int(b) for b in split(args.budgets)],
                                [int(s) for s in split(args.seeds)], names) if j not in done]
        print(f"{len(todo)} runs to do ({len(done)} in {args.json})", flush=True)
        with tempfile.TemporaryDirectory() as tmp:
            for i, (kind, name, budget, seed) in enumerate(todo):
                t0 = time.perf_counter()
                rec = run_one(kind, name, budget, seed, Path(tmp))
                with args.json.open("a") as fh:
                    fh.write(json.dumps(rec) + "\n")
                js = (f"J moving {rec['moving']['J']:.3g}, fixed {rec['fixed']['J']:.3g}"
                      if "error" not in rec else rec["error"])
                print(f"[{i + 1}/{len(todo)}] {kind} {name} budget {budget} seed {seed}: "
                      f"{js} ({time.perf_counter() - t0:.0f} s)", flush=True)
    records = read_records(args.json)
    truth = {(k, n): truth_j(k, n) for k, n in sorted({(r["kind"], r["waveform"])
                                                        for r in records}) if k != "clip"}
    print(table(records, truth))
    print()
    print(totals(records))


if __name__ == "__main__":
    main()
