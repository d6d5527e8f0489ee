"""Atomic file output: a result is either complete on disk or absent, never half-written."""

from __future__ import annotations

import errno
import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from .errors import DiskFullError


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success it is renamed onto `path`.

    Writers that take a file name (pandas, pyarrow, rerun) write into the yielded path; if
    they raise, the temporary file is removed and `path` is untouched.
    """
    path = Path(path)
    tmp_path = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        os.close(fd)
        tmp_path = Path(tmp)
        os.chmod(tmp_path, 0o666 & ~_umask())  # mkstemp creates 0600; results are for sharing
        yield tmp_path
        os.replace(tmp_path, path)
    except OSError as exc:
        if exc.errno in DISK_FULL:
            raise DiskFullError(disk_full_message(path)) from None
        raise
    finally:
        if tmp_path is not None and tmp_path.exists():
            tmp_path.unlink()


# No space (ENOSPC) or over quota (EDQUOT): the environment, not the data.
DISK_FULL = (errno.ENOSPC, errno.EDQUOT)
STAGE_PREFIX = ".vfensemble-stage-"
STAGING_PREFIXES = (STAGE_PREFIX, ".extract-")  # hidden folders files are staged in


def disk_full_message(path: str | os.PathLike | None) -> str:
    """The one line for a full disk: which output (a staged file is named by where it was
    going) and that nothing already written was lost."""
    if path is None:
        where = "an output file"
    else:
        path = Path(path)
        while path.parent.name.startswith(STAGING_PREFIXES):  # where it was going
            path = path.parent.parent / path.name
        where = str(path)
    return (f"{where}: no space left on the device while writing it; nothing already "
            "written was lost (files there before are as they were, this one was not "
            "created): free space and run the command again")


def check_output_folder(out: str | os.PathLike, names: Iterable[str] = (),
                        option: str = "--out") -> None:
    """Raise `OutputError` unless `out` is a folder (or can be made one) that can receive
    files called `names`: no part of it is a file, and no name is taken by a folder."""
    from .errors import OutputError

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{option} {out}: exists and is not a folder")
    existing = out
    while not existing.exists():  # the nearest existing ancestor must be a writable folder
        existing = existing.parent
    if not existing.is_dir():
        raise OutputError(f"{option} {out}: {existing} is a file, not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise OutputError(f"{option} {out}: {existing} is not writable")
    for name in names:
        if (out / name).is_dir():
            raise OutputError(f"{option} {out}: {out / name} is a folder, so {name} "
                              "cannot be written there")


@contextmanager
def staged_outputs(out: str | os.PathLike, names: Iterable[str] = (), option: str = "--out",
                   keep_on_interrupt: bool = False) -> Iterator[Path]:
    """Check `out` (see `check_output_folder`), then yield a hidden staging folder inside it.

    Enter this before computing: a bad `--out` is refused before any work. The command writes
    its files into the staging folder; when the block ends without error they are all moved
    into `out` (renames on one file system), so a failure leaves the previous results
    untouched and no half of a new set. `keep_on_interrupt`: Ctrl-C still moves what was
    staged (tune's best set so far). A folder made for a failed run is removed again.
    """
    from .errors import OutputError

    out = Path(out)
    check_output_folder(out, names, option)
    made = [p for p in (out, *out.parents) if not p.exists()]
    try:
        out.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(prefix=STAGE_PREFIX, dir=out))
    except OSError as exc:
        _remove_empty(made)
        raise OutputError(f"{option} {out}: cannot write there ({exc.strerror or exc})") from None
    done = False
    try:
        try:
            yield stage
        except KeyboardInterrupt:
            if keep_on_interrupt:
                _move_all(stage, out, option)
                done = True
            raise
        _move_all(stage, out, option)
        done = True
    finally:
        shutil.rmtree(stage, ignore_errors=True)
        if not done:
            _remove_empty(made)


def _move_all(stage: Path, out: Path, option: str) -> None:
    from .errors import OutputError

    items = sorted(stage.iterdir())
    for item in items:  # every target checked before the first rename: all or nothing
        target = out / item.name
        if target.is_dir() and not item.is_dir():
            raise OutputError(f"{option} {out}: {target} is a folder, so {item.name} cannot "
                              "be written there")
    for item in items:
        target = out / item.name
        if item.is_dir() and target.is_dir():
            shutil.rmtree(target)
        os.replace(item, target)


def _remove_empty(folders: list[Path]) -> None:
    for folder in folders:  # deepest first
        try:
            folder.rmdir()
        except OSError:
            break


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_atomic(path: str | os.PathLike, writer: Callable[[Path], Any]) -> Path:
    """Call `writer(tmp_path)` and move the result onto `path` atomically."""
    with atomic_path(path) as tmp:
        writer(tmp)
    return Path(path)


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    return write_atomic(path, lambda p: p.write_text(text))


def write_json_atomic(path: str | os.PathLike, obj: Any) -> Path:
    return write_text_atomic(path, json.dumps(obj, indent=2, default=_json_default) + "\n")


def read_toml(path: str | os.PathLike, error: type[Exception]) -> dict[str, Any]:
    """Parse a TOML file; a missing or malformed file raises `error` naming the path."""
    import tomllib

    path = Path(path)
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise error(f"{path}: no such file") from None
    except IsADirectoryError:
        raise error(f"{path}: is a folder, not a TOML file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise error(f"{path}: invalid TOML ({exc})") from None


def read_csv(path: str | os.PathLike, error: type[Exception]):
    """A CSV as a DataFrame; a missing or unparsable file raises `error` naming the path."""
    import pandas as pd

    path = Path(path)
    try:
        return pd.read_csv(path)
    except FileNotFoundError:
        raise error(f"{path}: no such file") from None
    except Exception as exc:  # pandas' parser errors carry the line
        raise error(f"{path}: unreadable CSV ({exc})") from None


def _json_default(obj: Any) -> Any:
    import numpy as np

    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serializable: {type(obj).__name__}")
