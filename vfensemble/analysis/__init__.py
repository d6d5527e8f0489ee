"""Analysis of edge waveforms: spectra, alignment, cycles, regimes (docs/model.md §3-4).

Plain functions over numpy arrays shaped (..., samples, channels) or (members, samples,
channels); `analyze` runs the whole feature table on one Waveform.
"""

from .alignment import Alignment as Alignment
from .alignment import align as align
from .alignment import least_squares_delay as least_squares_delay
from .comparison import error_variables as error_variables
from .cycles import CycleMetrics as CycleMetrics
from .cycles import cycle_metrics as cycle_metrics
from .f0 import short_clip_f0 as short_clip_f0
from .features import analyze as analyze
from .noise import noise_floor as noise_floor
from .regimes import REGIMES as REGIMES
from .regimes import Regimes as Regimes
from .regimes import classify_regimes as classify_regimes
from .regimes import first_harmonics as first_harmonics
from .regimes import sustained as sustained
from .spectra import Harmonics as Harmonics
from .spectra import amplitude_spectrum as amplitude_spectrum
from .spectra import interpolate_peak as interpolate_peak
from .spectra import interpolated_fft as interpolated_fft

__all__ = ["REGIMES", "Alignment", "CycleMetrics", "Harmonics", "Regimes", "align", "analyze",
           "amplitude_spectrum", "classify_regimes", "cycle_metrics", "error_variables",
           "first_harmonics", "interpolate_peak", "interpolated_fft", "noise_floor",
           "short_clip_f0", "sustained"]
