"""Mask images: the pixels of a camera's frames the lane detector must not read.

A dashcam sees its own bonnet, and many burn a timestamp or a logo into every frame.  Both stay in
place while the road moves under them, so their edges become lane-marking candidates at the same
place in every frame (the CULane sample's timestamp gave its host-left line a near end 0.4 m off the
paint).  A mask image, the size of the frames, is black (below mid-grey) where the detector must not
look and white elsewhere, as in OpenSfM and Mapillary.  Any format OpenCV reads; colour is read as
grey.

A file that cannot be read is a :class:`SourceError`; one of the wrong size, or that hides every
pixel, a :class:`ConfigError`.  Both name the file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import numpy.typing as npt

from edge_agent.errors import ConfigError, SourceError

BoolArray = npt.NDArray[np.bool_]


def read_mask(path: str | Path, size: tuple[int, int] | None = None) -> BoolArray:
    """The mask at ``path``: True where the detector may read.  ``size`` (width, height) is that of the
    frames it is for; None checks the file alone (the daemon, before it knows any camera)."""
    import cv2

    p = Path(path)
    where = f"mask {p}"
    if not p.is_file():
        raise SourceError(f"{where}: no such file")
    image = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise SourceError(f"{where}: not an image OpenCV can read")
    if size is not None and image.shape != (size[1], size[0]):
        raise ConfigError(f"{where} is {image.shape[1]}x{image.shape[0]} px but the frames are {size[0]}x{size[1]} px")
    # Mid-grey splits the two, so a mask saved as JPEG (its edges blurred) still reads as drawn.
    keep = np.asarray(image >= 128, dtype=np.bool_)
    if not keep.any():
        raise ConfigError(f"{where} hides every pixel (black is ignored, white is read)")
    return keep
