"""The camera file (CONTRACT §4, ``camera.json``) → :class:`~edge_agent.geo.camera.CameraModel`.

Every command and the processing API read camera files here, so they fail the same way: a file that
cannot be read as JSON is a :class:`SourceError`, impossible values a :class:`ConfigError`; both name
the file.
"""

from __future__ import annotations

from pathlib import Path

from edge_agent.errors import ConfigError, SourceError
from edge_agent.geo.camera import CameraModel
from edge_agent.sources.textfile import load_json


def read_camera(path: str | Path) -> CameraModel:
    p = Path(path)
    where = f"camera file {p}"
    data = load_json(p, where, SourceError)
    try:
        return CameraModel.from_dict(data)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
