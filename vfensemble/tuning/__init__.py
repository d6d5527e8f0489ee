"""Per-subject tuning (docs/model.md §4): the thesis' coarse and fine stages and a
global ensemble search against an experimental waveform; synthetic twins of the Wei subjects."""
