"""Every line of Rerun code in vfensemble lives in this package.

`_core` holds the shared helpers (an atomic `.rrd` writer, bulk time series with
`send_columns`, Markdown tables, read-back); one module per recording kind builds its
entity layout and blueprint on top of them (`simulation`, `analysis`, ...).
"""

from ._core import inspect_recording, read_recording, read_scalars, recording_file

__all__ = ["inspect_recording", "read_recording", "read_scalars", "recording_file"]
