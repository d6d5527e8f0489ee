"""simulation.rrd: one member's edges, masses, areas, pressure, flow and parameter table."""

from __future__ import annotations

from pathlib import Path

import rerun as rr
import rerun.blueprint as rrb

from ._core import LEFT_RGB, RIGHT_RGB, markdown_table, recording_file, send_markdown, send_series


def simulation_blueprint(segments: list[str], with_aero: bool) -> rrb.Blueprint:
    """Three stacked panels (one per segment, left and right overlaid) beside the areas,
    pressure and the parameter table."""
    edges = rrb.Vertical(*[rrb.TimeSeriesView(origin=f"/edges/{s}", name=f"{s} edges (cm)")
                           for s in segments])
    side: list = []
    if with_aero:
        side += [rrb.TimeSeriesView(origin="/aero/area", name="glottal areas (cm²)"),
                 rrb.TimeSeriesView(origin="/aero/pressure", name="pressure (g/(cm·ms²))")]
    side.append(rrb.TextDocumentView(origin="/parameters", name="parameters"))
    return rrb.Blueprint(rrb.Horizontal(edges, rrb.Vertical(*side), column_shares=[3, 2]),
                         collapse_panels=True)


def parameter_markdown(flat: dict[str, float], title: str) -> str:
    rows = [(k, v) for k, v in flat.items()]
    return f"# {title}\n\n" + markdown_table(rows, ["parameter", "value (g, cm, ms)"])


def write_simulation(path: str | Path, result, member: int = 0, title: str = "") -> Path:
    """Write member `member` of a SimulationResult to `path` (atomic)."""
    from ..waveform import segment_names

    n = result.ensemble.n
    segs = list(segment_names(n))
    t = result.time_ms
    edges = result.edges[member]
    ps = result.ensemble.member(member)
    bp = simulation_blueprint(segs, result.aero is not None)
    with recording_file(path, bp, recording_name=title or ps.name) as rec:
        for i, s in enumerate(segs):
            send_series(rec, f"edges/{s}", t, edges[:, [i, n + i]], ["left", "right"],
                        [LEFT_RGB, RIGHT_RGB])
        if result.states is not None:
            names = result.state_names
            X = result.states[member]
            per = 2 * n + 1
            for f, fold in enumerate(("left", "right")):
                cols = list(range(f * per, (f + 1) * per))
                send_series(rec, f"masses/{fold}", t, X[:, cols],
                            [names[c][2:] for c in cols])
        if result.aero is not None:
            A = result.aero[member]
            an = result.aero_names
            idx = {k: i for i, k in enumerate(an)}
            area_cols = [k for k in an if k.startswith("area")]
            send_series(rec, "aero/area", t, A[:, [idx[k] for k in area_cols]], area_cols)
            p_cols = [k for k in an if k.startswith("pressure")]
            send_series(rec, "aero/pressure", t, A[:, [idx[k] for k in p_cols]], p_cols)
            send_series(rec, "aero/flow", t, A[:, [idx["flow"]]], ["flow (cm³/ms)"])
        send_markdown(rec, "parameters", parameter_markdown(ps.flat(), title or ps.name))
        if result.diverged[member]:
            rec.log("events/diverged", rr.TextLog(
                f"diverged at {result.diverged_at_ms[member]:.4f} ms"), static=True)
    return Path(path)


__all__ = ["write_simulation", "simulation_blueprint"]
