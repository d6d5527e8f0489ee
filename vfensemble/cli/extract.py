"""`vfensemble extract`: high-speed video -> displacement waveforms."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from ..waveform import FS_RANGE_HZ
from ._app import app, bounded, default_out, echo, guarded, out_help

OUTPUTS = ("waveforms.csv", "waveforms.json", "area.csv", "masks.npy", "extraction.rrd")
OUT_HELP = out_help("extract", "video stem")


class Anterior(StrEnum):
    auto = "auto"
    top = "top"
    bottom = "bottom"
    left = "left"
    right = "right"


class LeftFold(StrEnum):
    image_left = "image-left"
    image_right = "image-right"


class AxisMode(StrEnum):
    fixed = "fixed"
    per_frame = "per-frame"


class Segmenter(StrEnum):
    network = "network"
    classical = "classical"


def _fractions(text: str) -> tuple[float, ...]:
    """--positions as a tuple (an option callback: a bad value is a usage error naming it)."""
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise typer.BadParameter(f"expected comma-separated fractions, got {text!r}") from None
    if not values or any(not 0.0 <= v <= 1.0 for v in values):
        raise typer.BadParameter(f"fractions must lie in [0, 1], got {text!r}")
    return values


@app.command()
def extract(
    video: Annotated[Path, typer.Argument(
        help="Video (mp4, avi), image folder (png, tif) or .npy.")],
    mask: Annotated[Path | None, typer.Option(
        "--mask", help="Glottis masks (video > 128, PNG folder or .npy) to use instead of "
        "the segmentation.")] = None,
    segmenter: Annotated[Segmenter, typer.Option(
        "--segmenter", help="network: the shipped U-Net (cv2.dnn); classical: darkening "
        "region and threshold.")] = Segmenter.network,
    model: Annotated[Path | None, typer.Option(
        "--model", help="ONNX network file for --segmenter network [default: the shipped "
        "one].")] = None,
    fps: Annotated[float | None, typer.Option(
        "--fps", callback=bounded(*FS_RANGE_HZ),
        help="Capture rate in Hz (else the BAGLS .meta beside the video; the container's rate "
        "is never used).")] = None,
    anterior: Annotated[Anterior, typer.Option(
        "--anterior", help="Image side of the anterior end; auto: the narrower end of the "
        "opening.")] = Anterior.auto,
    left_fold: Annotated[LeftFold, typer.Option(
        "--left-fold", help="Image side of the patient's left fold.")] = LeftFold.image_right,
    cm_per_px: Annotated[float | None, typer.Option(
        "--cm-per-px", callback=bounded(0, 1, lo_open=True),
        help="Calibration in cm per pixel.")] = None,
    glottal_length_cm: Annotated[float | None, typer.Option(
        "--glottal-length-cm", callback=bounded(0, 5, lo_open=True),
        help="Calibration: the glottal length in cm.")] = None,
    axis_mode: Annotated[AxisMode, typer.Option(
        "--axis", help="fixed: one axis through all open frames; per-frame: one per frame, "
        "closed frames hold the nearest.")] = AxisMode.fixed,
    positions: Annotated[str, typer.Option(
        "--positions", callback=_fractions,
        help="Probe fractions of the glottal length from the anterior end.")] = "0.25,0.5,0.75",
    save_masks: Annotated[bool, typer.Option(
        "--save-masks", help="Also write masks.npy (frames x height x width, bool).")] = False,
    out: Annotated[Path | None, typer.Option("--out", help=OUT_HELP)] = None,
) -> None:
    """Extract the six fold-edge waveforms and the glottal area from a high-speed video."""
    fractions = tuple(positions)  # parsed by its callback
    with guarded():
        from ..hsv import extract as run_extract
        from ..hsv import write_extraction
        from ..io import staged_outputs
        from ..recording.extraction import record_extraction

        out_dir = default_out(out, "extract", video.stem)
        with staged_outputs(out_dir, OUTPUTS) as stage:
            result = run_extract(video, mask, fps=fps, anterior=anterior.value,
                                 left_fold=left_fold.value, cm_per_px=cm_per_px,
                                 glottal_length_cm=glottal_length_cm,
                                 axis_mode=axis_mode.value, fractions=fractions,
                                 segmenter=segmenter.value, model=model)
            files = write_extraction(result, stage, save_masks=save_masks)
            files.append(record_extraction(stage / "extraction.rrd", result))
            written = [out_dir / p.name for p in files]
        o = result.meta["orientation"]
        echo(f"{len(result.masks)} frames at {result.waveform.fs_hz:g} Hz, "
             f"{result.meta['open_frames']} open; anterior {o['anterior']}, left fold "
             f"{o['left_fold']}; units {result.waveform.units}")
        for path in written:
            echo(str(path))
