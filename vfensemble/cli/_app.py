"""The shared Typer application object and the error boundary used by every command."""

from __future__ import annotations

import logging
import math
import os
import sys
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

import typer
from typer._click import exceptions as click_exc  # Typer bundles Click (pinned in pyproject)
from typer.core import TyperGroup

# Quiet Taichi before anything imports it (STYLE.md: banner and network version check).
os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "0")
os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")
# Rerun's writer thread logs its own failures on stderr; the command reports them itself.
os.environ.setdefault("RUST_LOG", "off")


class OneLineErrors(TyperGroup):
    """The command group with every usage error of the framework (missing argument, unknown
    option, bad option value) as one `error:` line on stderr and exit code 2, like the
    project's own errors, and warnings as one `warning:` line each (third-party warnings
    are not the user's concern; VFENSEMBLE_DEBUG=1 shows them). A caller that asks for
    `standalone_mode=False` gets Click's own behaviour (exceptions raised)."""

    def main(self, args: Any = None, prog_name: str | None = None,
             complete_var: str | None = None, standalone_mode: bool = True,
             **extra: Any) -> Any:
        if not standalone_mode:
            return super().main(args=args, prog_name=prog_name, complete_var=complete_var,
                                standalone_mode=False, **extra)
        with warnings.catch_warnings():
            if not os.environ.get("VFENSEMBLE_DEBUG"):
                warnings.simplefilter("ignore")
                # e.g. "Matplotlib is building the font cache" on a fresh install
                logging.getLogger("matplotlib").setLevel(logging.ERROR)
            from ..errors import VfWarning

            warnings.simplefilter("always", VfWarning)
            warnings.showwarning = _show_warning
            try:
                code = super().main(args=args, prog_name=prog_name, complete_var=complete_var,
                                    standalone_mode=False, **extra)
            except click_exc.NoArgsIsHelpError as exc:
                typer.echo(exc.ctx.get_help() if exc.ctx else exc.format_message())
                code = 0
            except click_exc.ClickException as exc:
                typer.echo(usage_line(exc), err=True)
                code = exc.exit_code
            except click_exc.Abort:
                typer.echo("interrupted", err=True)
                code = 130
        sys.exit(code if isinstance(code, int) else 0)  # commands return None on success


def usage_line(exc: Exception) -> str:
    """`error: <message> (see 'vfensemble CMD --help')` on one line."""
    message = " ".join(exc.format_message().split())
    ctx = getattr(exc, "ctx", None)
    hint = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
    return f"error: {message}{hint}"


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    typer.echo(f"warning: {' '.join(str(message).split())}", err=True)


app = typer.Typer(
    name="vfensemble",
    cls=OneLineErrors,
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
    except OSError as exc:
        from ..io import DISK_FULL, disk_full_message

        if exc.errno not in DISK_FULL:
            raise _internal(exc) from None
        raise fail(disk_full_message(exc.filename)) from None
    except KeyboardInterrupt:
        typer.echo("interrupted", err=True)
        raise typer.Exit(130) from None
    except (typer.Exit, typer.Abort):
        raise
    except Exception as exc:  # a bug, not bad input: still one line, exit 1
        raise _internal(exc) from None


def _internal(exc: Exception) -> BaseException:
    """A bug, not bad input: one line and exit 1 (the exception itself under
    VFENSEMBLE_DEBUG)."""
    if os.environ.get("VFENSEMBLE_DEBUG"):
        return exc
    return fail(f"internal error: {type(exc).__name__}: {exc} "
                "(set VFENSEMBLE_DEBUG=1 for a traceback)", code=1)


def run_guarded(fn: Callable[[], T]) -> T:
    with guarded():
        return fn()


def bounded(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
            unit: str = "") -> Callable[[Any], Any]:
    """An option callback that refuses NaN, infinities and values outside [lo, hi] (lo
    excluded with `lo_open`) with the allowed range; Click names the option and value."""
    left = "(" if lo_open else "["
    span = (f"{left}{_num(lo)}, {_num(hi)}]" if lo is not None and hi is not None else
            f"{'>' if lo_open else '>='} {_num(lo)}" if lo is not None else f"<= {_num(hi)}")
    suffix = f" {unit}" if unit else ""

    def check(value: Any) -> Any:
        if value is None:
            return value
        v = float(value)
        ok = (math.isfinite(v) and (lo is None or (v > lo if lo_open else v >= lo))
              and (hi is None or v <= hi))
        if not ok:
            raise typer.BadParameter(f"{_num(value)}{suffix} is outside the allowed range "
                                     f"{span}{suffix}")
        return value

    return check


def _num(x: float | None) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


RECORDINGS = Path("recordings")
DT_RANGE_MS = (1e-7, 1.0)  # RK4 steps: below 1e-7 ms a run takes days, above 1 ms it diverges

PRECISION_HELP = ("Kernel floats: f64 (default) or f32 (twice the SIMD lanes; accuracy in "
                  "docs/performance.md).")


def out_help(command: str, stem: str = "input stem") -> str:
    """The --out help of every command: one default rule, stated the same way."""
    return f"Output folder \\[default: recordings/{command}-<{stem}>/]."


def default_out(out: Path | None, command: str, stem: str) -> Path:
    """`out` if given, else `recordings/<command>-<stem>/` (the one rule for every command)."""
    return out if out is not None else RECORDINGS / f"{command}-{stem}"


def echo(text: str = "") -> None:
    typer.echo(text)


def stderr(text: str) -> None:
    sys.stderr.write(text + "\n")
