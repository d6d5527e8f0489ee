"""The Typer app: one command per task. Every command module registers itself on `app`."""

from __future__ import annotations

# Command modules register on import (each owns one command).
from . import analyze as _analyze  # noqa: F401
from . import asymmetry as _asymmetry  # noqa: F401
from . import bench as _bench  # noqa: F401
from . import classify as _classify  # noqa: F401
from . import extract as _extract  # noqa: F401
from . import map as _map  # noqa: F401
from . import review as _review  # noqa: F401
from . import simulate as _simulate  # noqa: F401
from . import sweep as _sweep  # noqa: F401
from . import tune as _tune  # noqa: F401
from ._app import app


def main() -> None:
    app()
