"""Output folders and files the commands write (``process --out``, ``simulate --out``, camera files).

A file appears under its final name only once it is complete: it is written beside it as
``NAME.part`` and renamed, so a full disk or a killed process never leaves a truncated file that a
later reader would take for a whole one.  Every failure is an :class:`OutputError` naming the path.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

from edge_agent.errors import OutputError, os_reason


def check_folder(path: Path, option: str = "--out") -> None:
    """Refuse a folder that can never be made, without creating anything (that waits for the inputs)."""
    if path.exists() and not path.is_dir():
        raise OutputError(f"{option} {path} exists and is not a folder")
    ancestor = next((p for p in path.parents if p.exists()), None)
    if ancestor is not None and not ancestor.is_dir():
        raise OutputError(f"{option} {path}: {ancestor} is not a folder")


def make_folder(path: Path, option: str = "--out") -> None:
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{option} {path}: cannot create the folder: {os_reason(exc)}") from None


def part_path(path: Path) -> Path:
    """Where ``path`` is written before the rename."""
    return path.with_name(path.name + ".part")


def write_atomic(path: Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` whole or not at all; OutputError naming ``path`` otherwise."""
    tmp = part_path(path)
    try:
        tmp.write_bytes(data)
        tmp.replace(path)
    except OSError as exc:
        in_the_way = next((p for p in (tmp, path) if p.is_dir()), None)
        # Never leave a partial file; but a folder the user has under that name is not ours to remove.
        if in_the_way != tmp:
            with contextlib.suppress(OSError):
                tmp.unlink(missing_ok=True)
        why = f"{in_the_way} is a folder" if in_the_way is not None else os_reason(exc)
        raise OutputError(f"cannot write {path}: {why}") from None
    return path


def remove_file(path: Path) -> None:
    try:
        path.unlink(missing_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot remove {path}: {os_reason(exc)}") from None
