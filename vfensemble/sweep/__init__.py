"""Ensemble sweeps over the model family: specs, members, shards,
local or Dask execution, and the maps of the asymmetry plane.

`load_spec(path)` -> `SweepSpec`; `run_sweep(spec, out)` writes a Parquet dataset of one row
per member; `build_maps(out)` bins it on the (Q_lr, Q_ap) plane and on the sweep's own axes.
"""

from .members import axis_points as axis_points
from .members import shard_members as shard_members
from .run import SweepError as SweepError
from .run import read_members as read_members
from .run import read_spec as read_spec
from .run import run_shard as run_shard
from .run import run_sweep as run_sweep
from .spec import Axis as Axis
from .spec import SweepSpec as SweepSpec
from .spec import load_spec as load_spec
from .spec import spec_from_mapping as spec_from_mapping

__all__ = ["Axis", "SweepError", "SweepSpec", "axis_points", "load_spec", "read_members",
           "read_spec", "run_shard", "run_sweep", "shard_members", "spec_from_mapping"]
