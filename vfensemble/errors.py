"""Domain errors. The CLI turns every `VfError` into one line on stderr and exit code 2."""


class VfError(Exception):
    """Base class: a problem with the user's input, stated in one line."""


class ParameterError(VfError, ValueError):
    """A parameter set, TOML file or subject that is invalid (names field and value)."""


class WaveformError(VfError, ValueError):
    """A waveform file that fails validation (names file, column and row)."""


class VideoError(VfError, ValueError):
    """A video, image folder or mask that cannot be used."""


class SpecError(VfError, ValueError):
    """A sweep spec or tuning option that is invalid."""


class OutputError(VfError, OSError):
    """An output location that cannot receive a command's files (names the path)."""


class DiskFullError(OutputError):
    """No space left (or over quota) on the device of an output; names the output."""


class VfWarning(UserWarning):
    """Input that is valid but unusual; the CLI prints it as one `warning:` line."""
