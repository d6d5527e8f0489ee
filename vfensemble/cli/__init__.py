"""The Typer app: one command per task. Every command module registers itself on `app`."""

from __future__ import annotations

from . import extract as _extract  # noqa: E402,F401
from ._app import app

# Command modules register on import (each owns one command).


def main() -> None:
    app()
