"""The shared Typer application object and the error boundary used by every command."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TypeVar

import typer

# Quiet Taichi before anything imports it (STYLE.md: banner and network version check).
os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "0")
os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")

app = typer.Typer(
    name="vfensemble",
    help="Ensemble simulation, analysis and tuning of body-cover vocal fold models.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

T = TypeVar("T")


def fail(message: str, code: int = 2) -> typer.Exit:
    """Print one line on stderr and return the Exit to raise."""
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(code)


@contextmanager
def guarded() -> Iterator[None]:
    """Map domain errors to one line on stderr and exit code 2; Ctrl-C to exit 130."""
    from ..errors import VfError

    try:
        yield
    except VfError as exc:
        raise fail(str(exc)) from None
    except FileNotFoundError as exc:
        raise fail(f"{exc.filename}: no such file") from None
    except KeyboardInterrupt:
        typer.echo("interrupted", err=True)
        raise typer.Exit(130) from None
    except (typer.Exit, typer.Abort):
        raise
    except Exception as exc:  # a bug, not bad input: still one line, exit 1
        if os.environ.get("VFENSEMBLE_DEBUG"):
            raise
        raise fail(f"internal error: {type(exc).__name__}: {exc} "
                   "(set VFENSEMBLE_DEBUG=1 for a traceback)", code=1) from None


def run_guarded(fn: Callable[[], T]) -> T:
    with guarded():
        return fn()


def echo(text: str = "") -> None:
    typer.echo(text)


def stderr(text: str) -> None:
    sys.stderr.write(text + "\n")
