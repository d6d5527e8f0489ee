"""Analysis of edge waveforms: spectra, alignment, cycles, regimes (MODEL.md sections 3-4)."""

from .f0 import short_clip_f0 as short_clip_f0

__all__ = ["short_clip_f0"]
