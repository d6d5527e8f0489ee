"""High-speed video of the glottis to displacement waveforms (docs/model.md §2).

`extract(...)` is the entry point; `write_extraction(...)` writes its files (the CLI
stages them; the recording is `recording.extraction.record_extraction`'s).
"""

from .axis import Axis as Axis
from .axis import clip_axes as clip_axes
from .axis import fit_axis as fit_axis
from .displacement import clip_displacements as clip_displacements
from .displacement import edge_displacements as edge_displacements
from .displacement import glottal_area as glottal_area
from .extract import Extraction as Extraction
from .extract import extract as extract
from .masks import read_masks as read_masks
from .output import write_extraction as write_extraction
from .segment import segment_glottis as segment_glottis
from .video import capture_rate as capture_rate
from .video import read_frames as read_frames
