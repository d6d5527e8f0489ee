"""vfensemble: ensembles of segmented body-cover vocal fold models (Wei 2012).

Public API re-exported here; each name lives in a one-concept module.
"""

from .errors import ParameterError, SpecError, VfError, VideoError, WaveformError
from .waveform import Waveform, channel_names, segment_names, write_waveform

__all__ = [
    "ParameterError", "SpecError", "VfError", "VideoError", "WaveformError",
    "Waveform", "channel_names", "segment_names", "write_waveform",
]
