"""vfensemble: ensembles of segmented body-cover vocal fold models (Wei 2012).

The public API, one plain function or value type per task; each lives in a one-concept
module. Heavy parts (Taichi, Rerun, OpenCV) load only when first used.

The folders follow the data: `model/` (parameter sets, ensembles) -> `kernels/` (Taichi)
-> `run/` (simulate: trajectories) -> `analysis/` (features) -> `tuning/`, `sweep/`,
`plane/` (fits, maps, the asymmetry plane) -> `recording/` (Rerun files); `hsv/` turns
high-speed video into waveforms (`waveform.py`, the file format), `cli/` is the commands.
"""

from .errors import ParameterError as ParameterError
from .errors import SpecError as SpecError
from .errors import VfError as VfError
from .errors import VideoError as VideoError
from .errors import WaveformError as WaveformError
from .model.ensemble import Ensemble as Ensemble
from .model.params import ParameterSet as ParameterSet
from .model.params import apply_q as apply_q
from .model.params import load_toml as load_toml
from .model.params import nominal as nominal
from .model.params import preset as preset
from .model.params import subject as subject
from .model.params import subject_ids as subject_ids
from .model.params import to_toml as to_toml
from .run.simulate import SimulationResult as SimulationResult
from .run.simulate import iter_chunks as iter_chunks
from .run.simulate import simulate as simulate
from .waveform import Waveform as Waveform
from .waveform import read_waveform as read_waveform
from .waveform import write_waveform as write_waveform


def __getattr__(name: str):
    """Lazy re-exports of the rooms that pull in larger dependencies."""
    lazy = {
        "analyze": ("analysis", "analyze"),
        "classify_regimes": ("analysis", "classify_regimes"),
        "error_variables": ("analysis", "error_variables"),
        "extract": ("hsv", "extract"),
        "asymmetry_factors": ("plane.asymmetry", "asymmetry_factors"),
        # Not "classify"/"sweep": those names were the submodules themselves.
        "classify_params": ("plane.classify", "classify"),
        "default_classifier": ("plane.classify", "default_classifier"),
        "PlaneClassifier": ("plane.classify", "PlaneClassifier"),
        "tune": ("tuning.tune", "tune"),
        "run_sweep": ("sweep", "run_sweep"),
    }
    if name not in lazy:
        raise AttributeError(f"module 'vfensemble' has no attribute {name!r}")
    import importlib

    module, attr = lazy[name]
    return getattr(importlib.import_module(f".{module}", __name__), attr)


__all__ = [
    "Ensemble", "ParameterError", "ParameterSet", "SimulationResult", "SpecError", "VfError",
    "VideoError", "Waveform", "WaveformError", "analyze", "apply_q", "asymmetry_factors",
    "classify_params", "classify_regimes", "default_classifier", "error_variables", "extract",
    "iter_chunks", "load_toml", "nominal", "preset", "read_waveform", "run_sweep", "simulate",
    "subject", "subject_ids", "to_toml", "tune", "write_waveform",
]
