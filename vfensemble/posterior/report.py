"""The posterior as `tune` reports it: the "posterior" block of report.json, its lines in
report.md and in the printed summary, and the draws in region.parquet."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .api import PRIORS, Posterior
from .unread import population_summary


def posterior_block(post: Posterior, check: dict[str, Any] | None) -> dict[str, Any]:
    """{"method", "prior", "regions": {"0.5": {"Q_lr": [lo, hi], "Q_ap": [lo, hi],
    "pieces": [...]}, "0.95": ...}, "class_probabilities", "predictive_check", ...}."""
    out = post.to_dict()
    out["predictive_check"] = check if check is not None else {"passed": None,
                                                               "reason": "not run"}
    return out


def refused_block(reason: str) -> dict[str, Any]:
    """The block when the estimator refused the waveform (the profile region answers)."""
    return {"method": "none: the estimator refused the waveform", "refused": reason,
            "predictive_check": {"passed": False, "reason": reason}}


def posterior_lines(block: dict[str, Any]) -> list[str]:
    """The summary's leading lines (plain text); they name the prior where it is not the
    default (`PRIORS[0]`)."""
    if "refused" in block:
        return [f"  posterior: refused ({block['refused']}); the profile region answers"]
    unread = block.get("method") == "prior"
    lines = ([f"  {population_summary(block)}; the population's regions and base rates "
              f"follow"] if unread else [])
    if block.get("prior", PRIORS[0]).split(" (")[0] != PRIORS[0]:  # "name (file)"
        lines.insert(0, f"  prior {block['prior']}")
    for lv, r in block["regions"].items():
        pieces = len(r["pieces"])
        lines.append(f"  {'population' if unread else 'posterior'} {float(lv):.0%} region: "
                     f"Q_lr [{r['Q_lr'][0]:.3f}, "
                     f"{r['Q_lr'][1]:.3f}], Q_ap [{r['Q_ap'][0]:.3f}, {r['Q_ap'][1]:.3f}]"
                     + (f" in {pieces} pieces" if pieces > 1 else ""))
    probs = block["class_probabilities"]
    lines.append(f"  {'population (base rates)' if unread else 'posterior'} class "
                 "probabilities: " + ", ".join(
        f"{c} {p:.2f}" for c, p in sorted(probs.items(), key=lambda kv: -kv[1])))
    if block.get("separates_classes") is False:
        lines.append("  " + separation_text(block))
    chk = block["predictive_check"]
    if chk.get("passed") is False:
        lines.append(f"  predictive check FAILED (p = {chk.get('p_value', 0):.3f}): the "
                     f"waveform is unlike the population; " + (
                         "no profile region either" if unread else "the profile region "
                         "answers"))
    elif chk.get("passed"):
        lines.append(f"  predictive check passed (p = {chk['p_value']:.2f}, "
                     f"{chk['sustained_replicates']} replicates)")
    return lines


def separation_text(block: dict[str, Any]) -> str:
    """The sentence that says the waveform cannot separate the classes."""
    if block.get("method") == "prior":
        return ("this waveform cannot separate the classes: its class probabilities are the "
                "population's base rates (none of the information of a certain answer)")
    return (f"this waveform cannot separate the classes: its class probabilities hold "
            f"{block['class_information']:.2f} of the information of a certain answer "
            f"(1 - entropy / the prior's entropy; below {block['separation_min']:g} the top "
            f"class is right little more often than the prior's most common class), so "
            f"they stay near the population's base rates")


def posterior_markdown(block: dict[str, Any]) -> str:
    """The section report.md leads with."""
    if "refused" in block:
        return (f"## Posterior\n\nRefused: {block['refused']}. The profile region below "
                f"answers.\n\n")
    rows = "\n".join(
        f"| {float(lv):.0%} | [{r['Q_lr'][0]:.3f}, {r['Q_lr'][1]:.3f}] | "
        f"[{r['Q_ap'][0]:.3f}, {r['Q_ap'][1]:.3f}] | {len(r['pieces'])} |"
        for lv, r in block["regions"].items())
    probs = " · ".join(f"{c} {p:.2f}" for c, p in block["class_probabilities"].items())
    chk = block["predictive_check"]
    if block.get("method") == "prior":
        return unread_markdown(block, rows)
    verdict = ("passed" if chk.get("passed") else "FAILED: the waveform is unlike the "
               "population the estimator learned; read the profile region instead")
    sep = (f"Note: {separation_text(block)}.\n\n"
           if block.get("separates_classes") is False else "")
    return (f"## Posterior\n\n{block['method']}; prior {block['prior']}.\n\n"
            f"| level | Q_lr | Q_ap | pieces |\n|---|---|---|---|\n{rows}\n\n"
            f"Class probabilities: {probs}.\n\n{sep}Predictive check: {verdict} "
            f"(p = {chk.get('p_value', float('nan')):.3f}).\n\n")


def unread_markdown(block: dict[str, Any], rows: str) -> str:
    """report.md's section for a population answer (`unread` module docstring)."""
    chk = block["predictive_check"]
    probs = " · ".join(f"{c} {p:.2f}" for c, p in block["class_probabilities"].items())
    return (f"## Posterior: the plane cannot be read from this clip\n\n"
            f"{population_summary(block)[0].upper()}{population_summary(block)[1:]}.\n\n"
            f"Predictive check of the posterior: FAILED (p = "
            f"{chk.get('p_value', float('nan')):.3f}): the waveform is unlike the population "
            f"the estimator learned.\n\n{block['method_detail']}.\n\n"
            f"| level | Q_lr (population) | Q_ap (population) | pieces |\n|---|---|---|---|\n"
            f"{rows}\n\nClass probabilities (the population's base rates): {probs}.\n\n"
            f"Note: {separation_text(block)}.\n\n")


def write_samples(path: Path, post: Posterior) -> Path:
    """region.parquet of the posterior: one row per draw (Q_lr, Q_ap, log density on the
    plane, the plane classifier's label), atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ..io import write_atomic
    from ..plane.classify import default_classifier

    q = post.samples
    labels = default_classifier().predict(q[:, 0], q[:, 1]).labels.astype(str)
    table = pa.table({"Q_lr": q[:, 0], "Q_ap": q[:, 1],
                      "log_density": np.asarray(post.log_density, dtype=np.float64),
                      "label": labels})
    table = table.replace_schema_metadata({b"kind": b"posterior samples",
                                          b"complete": b"true"})
    return write_atomic(path, lambda p: pq.write_table(table, p))


def posterior_answer(target: Any, seed: int = 0, prior: str = PRIORS[0]
                     ) -> tuple[Posterior | None, dict[str, Any]]:
    """(posterior or None, its report block) for a waveform: the posterior under the
    shipped `prior` (`api.PRIORS`) and its predictive check (`check.predictive_check`), or
    the refusal of a waveform no estimator of that prior was trained for. `passed` False
    (or a refusal) means: answer with the profile region. The kernel must be initialized
    (the check simulates)."""
    import time

    from ..errors import WaveformError
    from .api import check_supported, posterior, select_estimator
    from .check import predictive_check

    t0 = time.perf_counter()
    where = getattr(target, "path", "") or "waveform"
    try:
        est = select_estimator(float(target.fs_hz), int(target.data.shape[0]), where, prior)
        post = posterior(target, estimator=est, seed=seed)
    except WaveformError as exc:
        return None, refused_block(str(exc))
    frames, _ = check_supported(target.data, target.fs_hz, target.units, est)
    block = posterior_block(post, predictive_check(frames, est, seed=seed,
                                                   fs_hz=float(target.fs_hz)))
    block["wall_s"] = time.perf_counter() - t0
    return post, block


def check_failure(check: dict[str, Any]) -> str:
    """Why the predictive check failed, in words: "the posterior's predictive check fails
    (p = 0.005)" (or the check's own reason where it could not compute p)."""
    why = check.get("reason") or f"p = {check.get('p_value', float('nan')):.3f}"
    return f"the posterior's predictive check fails ({why})"


def unread_answer(answer: tuple[Posterior, dict[str, Any]], why: str
                  ) -> tuple[Posterior, dict[str, Any]]:
    """The population answer (`unread` module docstring) in place of a posterior whose
    predictive check failed (`answer`, from `posterior_answer`), where nothing else answers:
    `why` says what else failed (no fit, no profile region); the check's failure is added."""
    from .unread import population_posterior, unread_block

    post, block = answer
    pop = population_posterior(post.estimator)
    out = unread_block(pop, f"{why}; {check_failure(block['predictive_check'])}",
                       block["predictive_check"])
    out["wall_s"] = block.get("wall_s")
    return pop, out


def read_posterior_folder(folder: Path, rep: dict[str, Any], points: Any,
                          option: str) -> dict[str, Any]:
    """A tune folder answered by the posterior (its report.json `rep`, its region.parquet
    `points`), in the form `tuning.region.read_tuned` returns a profile region: its 95 %
    region (pieces as joint boxes), the posterior class probabilities, the sentence that the
    waveform cannot separate the classes where it cannot (`separation`, else None), the
    densest draw as the point, and the draws as `points` with `inside` (in the 95 % HDR)."""
    from ..errors import SpecError

    block = rep["posterior"]
    if "log_density" not in points.columns:
        raise SpecError(f"{option} {folder / 'region.parquet'}: holds no posterior draws")
    r = block["regions"]["0.95"]
    ld = points["log_density"].to_numpy()
    points = points.assign(inside=ld >= np.quantile(ld, 0.05))
    best = points.iloc[int(np.argmax(ld))]
    region = {"level": 0.95, "Q_lr": r["Q_lr"], "Q_ap": r["Q_ap"],
              "pieces": [{"axis": "joint", **p} for p in r["pieces"]],
              "method": block["method"]}
    return {"folder": str(folder), "waveform": rep.get("waveform", ""), "region": region,
            "class_probabilities": block["class_probabilities"],
            "separation": (separation_text(block) if block.get("separates_classes") is False
                           else None),
            "unreadable": (population_summary(block) if block.get("method") == "prior"
                           else None),
            "point": {"Q_lr": float(best["Q_lr"]), "Q_ap": float(best["Q_ap"]),
                      "source": ("the densest population draw (the plane cannot be read "
                                 "from this waveform)" if block.get("method") == "prior"
                                 else "the densest posterior draw")}, "points": points}
