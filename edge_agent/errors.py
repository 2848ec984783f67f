"""Domain errors of the edge agent. The CLI turns them into a one-line reason and exit status 1."""

from __future__ import annotations


class EdgeError(Exception):
    """Base class of every error the edge agent reports to its user."""


class SourceError(EdgeError):
    """A recording, GNSS log, map file or camera file that cannot be read as what it claims to be."""


class ConfigError(EdgeError):
    """A configuration or scenario file with a missing, unknown or impossible value."""


class OutputError(EdgeError):
    """An output folder or file (``--out``) that cannot be created or written."""


class ModelError(EdgeError):
    """An ONNX model whose card or outputs do not match."""


def os_reason(exc: OSError) -> str:
    """What went wrong with a file, in the system's words ("No space left on device")."""
    return exc.strerror or str(exc)


def check_range(value: float, what: str, bounds: tuple[float, float], unit: str = "") -> float:
    """``value``, or ConfigError saying ``what`` and its range (NaN is outside every range)."""
    lo, hi = bounds
    if not lo <= value <= hi:
        raise ConfigError(f"{what} {value:g} is outside {lo:g}..{hi:g}" + (f" {unit}" if unit else ""))
    return value


class UplinkError(EdgeError):
    """A failed exchange with the cloud; ``retryable`` tells the sender whether to try again."""

    def __init__(self, message: str, *, retryable: bool, status: int | None = None) -> None:
        super().__init__(message)
        self.retryable = retryable
        self.status = status
