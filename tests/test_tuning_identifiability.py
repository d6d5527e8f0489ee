"""What the twins can and cannot tell: parameter sets found by `tune`
that fit a twin as well as the set that made it, at a Q_lr far from it
(`vfensemble/data/synthetic/lookalikes/`, README there).

`*_J`: the property the lookalikes document: J's terms other than the time-domain error
(peak-to-peak h̃ and amplitude spectra, which carry the noise bias) let a set whose aligned
time-domain error is larger score within the noise floor of the generating set, so J with
its default weights cannot tell them apart; the likelihood's misfit (`misfit_cm2`) and J
with that term weighted 10 × (`tune --time-weight 10`) rank the generating set first.
`*_time`: the time-domain error alone (the likelihood under the camera's Gaussian noise)
does not rank the generating set first either: to within 1 % of its error, the lookalike
reproduces the waveform at a Q_lr 0.37 away. No search can pin Q_lr there.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vfensemble.model.ensemble import Ensemble
from vfensemble.model.params import load_toml, subject
from vfensemble.plane.asymmetry import asymmetry_factors
from vfensemble.tuning.objective import FINE, SETTLED, Objective, Tolerances, Tracker
from vfensemble.tuning.twins import SYNTHETIC_DIR
from vfensemble.waveform import read_waveform

LOOKALIKES = SYNTHETIC_DIR / "lookalikes"


def evaluate(sid: str, name: str, lengths, weight: float = 1.0):
    wf = read_waveform(SYNTHETIC_DIR / f"{sid}.csv")
    obj = Objective(wf, lengths, Tolerances(), Tracker(time_weight=weight))
    look = load_toml(Path(LOOKALIKES / name))
    ev = obj(Ensemble.from_sets([subject(sid), look]))
    q = [float(asymmetry_factors(ps)["Q_lr"]) for ps in (subject(sid), look)]
    return ev, q


@pytest.mark.parametrize("sid, lengths", [("H1", FINE), ("P1", SETTLED), ("U2", SETTLED)])
def test_default_objective_cannot_tell_a_lookalike_that_the_likelihood_rejects(sid, lengths):
    from vfensemble.tuning.objective import pixel_cm_of

    ev, (q_true, q_look) = evaluate(sid, f"{sid}_J.toml", lengths)
    assert ev.sustained.all()
    wf = read_waveform(SYNTHETIC_DIR / f"{sid}.csv")
    floor = Objective(wf, lengths, Tolerances(), Tracker()).noise_floor(pixel_cm_of(wf))
    assert ev.objective[1] <= ev.objective[0] + floor
    assert abs(q_look - q_true) >= 0.08
    assert ev.time_rms_cm[1] > 1.05 * ev.time_rms_cm[0]
    assert ev.misfit_cm2[1] > 1.1 * ev.misfit_cm2[0]
    heavy, _ = evaluate(sid, f"{sid}_J.toml", lengths, weight=10.0)
    assert heavy.objective[0] < heavy.objective[1]


@pytest.mark.parametrize("sid", ["U2", "U4"])
def test_paralysis_twins_have_time_domain_lookalikes_far_in_q_lr(sid):
    ev, (q_true, q_look) = evaluate(sid, f"{sid}_time.toml", SETTLED)
    assert ev.sustained.all()
    assert ev.time_rms_cm[1] <= 1.01 * ev.time_rms_cm[0]
    assert abs(q_look - q_true) >= 0.3
    # Both at the camera's noise: 1 pixel rms plus quantization, 0.00488 cm.
    assert np.all(ev.time_rms_cm < 0.0051)
