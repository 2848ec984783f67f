"""User-written text files (camera files, model cards, scenarios, the daemon's configuration).

One place turns every way such a file can fail to load into a one-line error of the caller's class
that names the file: unreadable, not UTF-8, not JSON or YAML, or JSON/YAML that the parser accepts
but Python cannot hold (an integer past the interpreter's digit limit, nesting deeper than the
recursion limit, an impossible YAML date).  Checking the values is the caller's business.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from edge_agent.errors import EdgeError, os_reason

ErrorClass = type[EdgeError]


def read_text(path: Path, where: str, error: ErrorClass) -> str:
    """The file's text; ``where`` names it in the error (e.g. ``camera file cam.json``)."""
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{where}: byte offset {exc.start}: not UTF-8 text") from None
    except OSError as exc:
        raise error(f"{where}: cannot read it: {os_reason(exc)}") from None


def _one_line(exc: BaseException) -> str:
    # YAML's messages span lines (they quote the offending mark); the CLI's reason is one line.
    return " ".join(str(exc).split())


def _value_reason(exc: ValueError) -> str:
    # The digit limit's message ends in advice for programmers ("; use sys.set_int_max_str_digits()").
    return _one_line(exc).split("; ")[0]


def parse_json(text: str, where: str, error: ErrorClass) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise error(f"{where}: line {exc.lineno}, column {exc.colno}: not valid JSON: {exc.msg}") from None
    except ValueError as exc:  # an integer of more digits than int() converts
        raise error(f"{where}: not usable JSON: {_value_reason(exc)}") from None
    except RecursionError:
        raise error(f"{where}: not usable JSON: nested too deeply") from None


def parse_yaml(text: str, where: str, error: ErrorClass) -> Any:
    import yaml

    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise error(f"{where}: not valid YAML: {_one_line(exc)}") from None
    except ValueError as exc:  # a date like 2026-13-45, or an integer past the digit limit
        raise error(f"{where}: not usable YAML: {_value_reason(exc)}") from None
    except RecursionError:
        raise error(f"{where}: not usable YAML: nested too deeply") from None


def load_json(path: Path, where: str, error: ErrorClass) -> Any:
    return parse_json(read_text(path, where, error), where, error)


def load_yaml(path: Path, where: str, error: ErrorClass) -> Any:
    return parse_yaml(read_text(path, where, error), where, error)
