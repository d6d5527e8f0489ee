"""What the summary must hold: the baseline recording (256 ms, 1 px, 2000 frames/s, 3
probes) read with 3 harmonics per channel (the shipped 65 features, `rec_base`) and with 8
(`sum_harm8`, `posterior.settings.SUMMARIES`), one estimator each trained alike on the same
simulated patients and calibrated on the same held-out ones, as in
benchmarks/recording_requirements.py. The tempered-SMC check (docs/posterior.md, section 5)
says the six edges hold far more than the amortized regions use; this measures how much
of it more harmonics recover. Writes benchmarks/results/summary_harmonics.json.

    python tools/simulate_settings.py out/settings --members 50000 --settings rec_base sum_harm8
    python tools/simulate_settings.py out/settings_heldout --members 3000 --seed 8 \
        --settings rec_base sum_harm8
    python benchmarks/summary_harmonics.py [--epochs 15 --hidden 96 --members 50000]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from recording_requirements import train
from setting_calibration import calibrate, cpu_name, heldout_rows

from vfensemble.io import write_json_atomic
from vfensemble.posterior import load_estimator

ROOT = Path(__file__).resolve().parent.parent
SETTINGS = ("rec_base", "sum_harm8")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--train", type=Path, default=ROOT / "out" / "settings")
    ap.add_argument("--heldout", type=Path, default=ROOT / "out" / "settings_heldout")
    ap.add_argument("--work", type=Path, default=ROOT / "out" / "sum_est")
    ap.add_argument("--epochs", type=int, default=15)
    ap.add_argument("--hidden", type=int, default=96)
    ap.add_argument("--members", type=int, default=50000)
    ap.add_argument("--json", type=Path,
                    default=ROOT / "benchmarks" / "results" / "summary_harmonics.json")
    args = ap.parse_args()
    rows = []
    for name in SETTINGS:
        est = load_estimator(str(train(name, args)))
        names = list(est.meta["features"])
        feats, q, truth, _, _ = heldout_rows(args.heldout, name, names)
        cal = calibrate(est, feats, q, truth)
        cal.pop("_info")
        cal.pop("_ev")
        rows.append({"setting": name, "features": len(names),
                     "harmonics": est.meta["setting"]["harmonics"],
                     "training_rows": est.meta["training_rows"],
                     "train_s": est.meta["train_s"], "temperature": est.meta["temperature"],
                     "best_validation_nll": est.meta["best_validation_nll"], **cal})
        print(json.dumps({k: rows[-1][k] for k in ("setting", "features", "coverage",
                                                   "mean_widths", "classes")}), flush=True)
    write_json_atomic(args.json, {"cpu": cpu_name(), "threads": 2,
                                  "network": {"hidden": args.hidden, "hidden_layers": 3,
                                              "components": 8, "epochs": args.epochs},
                                  "training_members": args.members, "settings": rows})


if __name__ == "__main__":
    main()
