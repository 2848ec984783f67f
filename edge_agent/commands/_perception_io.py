"""I/O helpers of the perception commands (detect, calibrate, doctor): images and JSON out.

Camera files are read by :mod:`edge_agent.sources.camera_file`, shared with ``process``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from edge_agent.errors import SourceError


def read_image(path: str | Path) -> npt.NDArray[np.uint8]:
    import cv2

    p = Path(path)
    if not p.is_file():
        raise SourceError(f"image {p}: no such file")
    image = cv2.imread(str(p), cv2.IMREAD_COLOR)
    if image is None:
        raise SourceError(f"image {p}: not an image OpenCV can read")
    return np.asarray(image, dtype=np.uint8)


def write_json(path: str | Path, data: Any) -> None:
    from edge_agent.errors import OutputError, os_reason
    from edge_agent.output import write_atomic

    p = Path(path)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot write {p}: {os_reason(exc)}") from None
    write_atomic(p, (json.dumps(data, indent=2) + "\n").encode("utf-8"))
