"""A bird's-eye sampling grid on the road: the image resampled where lane markings can be.

The grid has one row per forward distance ``x`` and one column per lateral offset ``y`` (column 0 is the
leftmost, +y).  Because the columns are equally spaced in metres, a marking of known width covers the
same number of grid cells on every row: the per-row marking width of the perspective image, which the
camera model fixes, becomes a constant.  The rows are spaced more closely near the camera and more
widely far away (a fixed fraction of the distance), which keeps them roughly evenly spaced in the image.

Sampling is one ``cv2.remap`` from the full-resolution frame through a precomputed map (lens
distortion included, because the map comes from :meth:`CameraModel.vehicle_to_image`), so its cost
depends on the grid size only, not on the frame size.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import cv2
import numpy as np
import numpy.typing as npt

from edge_agent.errors import ConfigError
from edge_agent.geo.camera import CameraModel

FloatArray = npt.NDArray[np.float64]
Float32Array = npt.NDArray[np.float32]
BoolArray = npt.NDArray[np.bool_]
FULL_RANGE = (0, 255)  # black and white of 8-bit BGR and of full-range luma


@dataclass(frozen=True)
class Roi:
    """Where to look for lane markings.

    The ground window is ``x_near..x_far`` metres ahead and ``±y_half`` metres sideways (``x_near`` None:
    from where the bottom of the frame meets the road, but at least 2 m).  The image box
    (pixels of the input frame, ``None`` = the whole frame) excludes the skyline, the bonnet or an
    overlay: grid cells whose pixel falls outside it are ignored.  ``mask`` does the same for any shape
    (the arc of a bonnet, a burnt-in timestamp, a mount): one boolean per pixel of the frame, ``False``
    where the detector must not look.  Two ROIs compare equal whatever their masks.
    """

    x_near: float | None = None
    x_far: float = 50.0
    y_half: float = 7.0
    image_box: tuple[float, float, float, float] | None = None  # (u0, v0, u1, v1)
    mask: BoolArray | None = field(default=None, compare=False, repr=False)  # (height, width)

    def __post_init__(self) -> None:
        if self.x_near is not None and not (0.5 <= self.x_near < self.x_far <= 300.0):
            raise ValueError(f"ROI needs 0.5 <= x_near < x_far <= 300 m, got {self.x_near}..{self.x_far}")
        if not (self.x_far > 2.5 and 1.0 <= self.y_half <= 30.0):
            raise ValueError(f"ROI needs x_far > 2.5 m and a half width of 1..30 m, got {self.x_far}, {self.y_half}")
        if self.image_box is not None:
            u0, v0, u1, v1 = self.image_box
            if not (u1 > u0 and v1 > v0):
                raise ValueError(f"ROI image box {self.image_box} is empty")
        if self.mask is not None and (self.mask.ndim != 2 or self.mask.dtype != np.bool_):
            raise ValueError(f"ROI mask must be a 2-D array of booleans, got {self.mask.dtype} {self.mask.shape}")

    @classmethod
    def image_rows(
        cls,
        width: int,
        height: int,
        top: float | None = None,
        bottom: float | None = None,
        mask: BoolArray | None = None,
    ) -> Roi:
        """The default ground window, reading only image rows ``top..bottom`` (sky above, bonnet below)
        and, with a ``mask``, only its true pixels."""
        if top is None and bottom is None:
            return cls(mask=mask)
        v0 = 0.0 if top is None else float(top)
        v1 = float(height) if bottom is None else float(bottom)
        box = (0.0, v0, float(width), v1)
        if not all(np.isfinite(box)):
            raise ValueError(f"ROI rows must be finite numbers, got {box[1]:g}..{box[3]:g}")
        if box[1] >= height or box[3] <= 0:
            raise ValueError(f"ROI rows {box[1]:g}..{box[3]:g} leave nothing of the {height} rows of the frame")
        if box[1] >= box[3]:
            raise ValueError(f"ROI rows {box[1]:g}..{box[3]:g} are empty: the top row must lie above the bottom one")
        return cls(image_box=box, mask=mask)


@dataclass(frozen=True)
class GridSpacing:
    """Resolution of the grid: a lateral step, and forward steps of ``row_step_px`` image rows.

    Following the image rows means a small mark far away (a raised pavement marker, a short dash) is
    never stepped over; near the camera, where one image row is a few centimetres of road, the step is
    held at ``dx_min``.
    """

    dy: float = 0.06
    dx_min: float = 0.1
    row_step_px: float | None = None  # None: 1 px up to 959 rows, then height // 480 (3 px at 1440 rows)


def forward_distances(camera: CameraModel, x_near: float, x_far: float, spacing: GridSpacing) -> FloatArray:
    """Row distances from ``x_near`` to ``x_far``, each about ``row_step_px`` image rows from the last."""
    fine = np.geomspace(x_near, x_far, 4000)
    rows = camera.vehicle_to_image(np.column_stack([fine, np.zeros_like(fine)]))[:, 1]
    step = spacing.row_step_px if spacing.row_step_px is not None else float(max(1, camera.height // 480))
    xs = [x_near]
    v_last = rows[0]
    for x, v in zip(fine, rows, strict=True):
        if x - xs[-1] >= spacing.dx_min and v_last - v >= step:
            xs.append(float(x))
            v_last = v
    return np.asarray(xs)


def near_distance(camera: CameraModel, roi: Roi) -> float:
    """The ROI's near edge: as given, or where the bottom centre of the frame meets the road."""
    if roi.x_near is not None:
        return roi.x_near
    ground = camera.image_to_vehicle([[camera.cx, camera.height - 1.0]])
    x = float(ground[0, 0])
    return max(2.0, x) if np.isfinite(x) else 2.0


# Less than this and no marking can be followed: too few rows to fit a boundary's curve, or a strip
# narrower than the space between a marking and its neighbour.
MIN_ROWS = 10
MIN_WIDTH_M = 2.0


def _check_usable(camera: CameraModel, roi: Roi, xs: FloatArray, valid: BoolArray, dy: float) -> None:
    """ConfigError unless the image shows enough of the ground window to detect anything on."""
    rows = int(valid.any(axis=1).sum())
    width = float(valid.sum(axis=1).max(initial=0)) * dy
    if rows >= MIN_ROWS and width >= MIN_WIDTH_M:
        return
    frame = f"the {camera.width}x{camera.height} image" + (" box" if roi.image_box is not None else "")
    frame += ", where the mask allows," if roi.mask is not None else ""
    if xs[0] >= roi.x_far:
        seen = f"the bottom of {frame} meets the road {xs[0]:.0f} m ahead, beyond the {roi.x_far:g} m searched"
    else:
        seen = (
            f"{frame} shows {rows} rows of the road {xs[0]:.1f}..{roi.x_far:g} m ahead, at most {width:.1f} m "
            f"across (needs {MIN_ROWS} rows, {MIN_WIDTH_M:g} m across)"
        )
    suspects = "fx, fy, dist and pitch_deg" + (", and the ROI's image rows" if roi.image_box is not None else "")
    suspects += ", and the mask" if roi.mask is not None else ""
    raise ConfigError(f"the camera sees no usable road area: {seen}; check {suspects}")


def _mask_at(mask: BoolArray, px: Float32Array | FloatArray, valid: BoolArray, camera: CameraModel) -> BoolArray:
    """The mask at each cell's nearest pixel (cells outside the frame read pixel (0, 0): the caller
    keeps them invalid)."""
    if mask.shape != (camera.height, camera.width):
        raise ConfigError(
            f"the ROI mask is {mask.shape[1]}x{mask.shape[0]} px but the camera's frames are "
            f"{camera.width}x{camera.height} px"
        )
    u = np.clip(np.rint(np.where(valid, px[..., 0], 0.0)), 0, camera.width - 1).astype(np.intp)
    v = np.clip(np.rint(np.where(valid, px[..., 1], 0.0)), 0, camera.height - 1).astype(np.intp)
    return np.asarray(mask[v, u], dtype=np.bool_)


@dataclass(frozen=True)
class GroundGrid:
    """The sampling grid of one camera: distances, offsets, remap tables and the valid-cell mask."""

    camera: CameraModel
    roi: Roi
    xs: FloatArray  # (R,) forward distance of each row, increasing
    ys: FloatArray  # (C,) lateral offset of each column, decreasing (left to right in the image)
    pixels: Float32Array  # (R, C, 2) source pixel of each cell
    valid: BoolArray  # (R, C) the cell is inside the image box and below the horizon
    _maps: tuple[npt.NDArray[np.int16], npt.NDArray[np.uint16]] = field(repr=False, compare=False)
    _cache: dict[int, BoolArray] = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def build(cls, camera: CameraModel, roi: Roi, spacing: GridSpacing | None = None) -> GroundGrid:
        spacing = spacing or GridSpacing()
        xs = forward_distances(camera, near_distance(camera, roi), roi.x_far, spacing)
        n_cols = round(2 * roi.y_half / spacing.dy) + 1
        ys = np.linspace(roi.y_half, -roi.y_half, n_cols)
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        px = camera.vehicle_to_image(np.column_stack([gx.ravel(), gy.ravel()])).reshape(len(xs), n_cols, 2)
        u0, v0, u1, v1 = roi.image_box or (0.0, 0.0, float(camera.width), float(camera.height))
        u0, v0 = max(u0, 0.0), max(v0, 0.0)
        u1, v1 = min(u1, camera.width - 1.0), min(v1, camera.height - 1.0)
        with np.errstate(invalid="ignore"):
            valid = (px[..., 0] >= u0) & (px[..., 0] <= u1) & (px[..., 1] >= v0) & (px[..., 1] <= v1)
        valid &= np.isfinite(px).all(axis=2)
        if roi.mask is not None:
            valid &= _mask_at(roi.mask, px, valid, camera)
        _check_usable(camera, roi, xs, valid, spacing.dy)
        # Cells outside the frame read a constant border; they are masked out downstream anyway.
        safe = np.where(valid[..., None], px, -10.0).astype(np.float32)
        mx, my = np.ascontiguousarray(safe[..., 0]), np.ascontiguousarray(safe[..., 1])
        map1, map2 = cv2.convertMaps(mx, my, cv2.CV_16SC2)
        maps = (np.asarray(map1, np.int16), np.asarray(map2, np.uint16))
        return cls(camera, roi, xs, ys, safe, valid, maps)

    @property
    def dy(self) -> float:
        return float(self.ys[0] - self.ys[1])

    def column_of(self, lateral: npt.ArrayLike) -> FloatArray:
        """The grid column (fractional) of lateral offsets ``y`` in metres; column 0 is the leftmost."""
        return np.asarray((self.ys[0] - np.asarray(lateral, dtype=np.float64)) / self.dy)

    def lateral_of(self, column: npt.ArrayLike) -> FloatArray:
        """The lateral offset (m) of grid columns, fractional ones included: the inverse of :meth:`column_of`."""
        return np.asarray(self.ys[0] - np.asarray(column, dtype=np.float64) * self.dy)

    def valid_with_sides(self, t: int) -> BoolArray:
        """Cells whose side windows at ``t`` cells are inside the image too (cached per ``t``)."""
        mask = self._cache.get(t)
        if mask is None:
            mask = self.valid.copy()
            mask[:, t:-t] &= self.valid[:, : -2 * t] & self.valid[:, 2 * t :]
            mask[:, :t] = False
            mask[:, -t:] = False
            self._cache[t] = mask
        return mask

    @property
    def lateral_resolution(self) -> FloatArray:
        """Metres of road across one image pixel, per row (median over the row's valid cells)."""
        step = np.hypot(*np.diff(self.pixels, axis=1).transpose(2, 0, 1))  # (R, C-1) px between neighbours
        ok = self.valid[:, 1:] & self.valid[:, :-1]
        per_row = np.array([np.median(s[k]) if k.any() else np.nan for s, k in zip(step, ok, strict=True)])
        res = self.dy / np.where(per_row > 0, per_row, np.nan)
        return np.asarray(np.where(np.isfinite(res), res, np.nanmax(res) if np.isfinite(res).any() else self.dy))

    @property
    def row_lengths(self) -> FloatArray:
        """Forward length (m) that each row stands for, for coverage measures."""
        return np.asarray(np.gradient(self.xs))

    def sample(self, image: npt.NDArray[np.uint8], luma_levels: tuple[int, int] = FULL_RANGE) -> npt.NDArray[np.uint8]:
        """The grid's 8-bit brightness image (luma; yellow paint keeps ~90 % of the contrast of white).

        ``image`` is a BGR frame, or a single-channel luma frame whose black and white are
        ``luma_levels`` (a video decoder's own luma plane is 16..235).  Luma is stretched to 0..255 on
        the grid, not on the frame: the grid is ~1 % of a large frame's pixels.
        """
        if image.shape[:2] != (self.camera.height, self.camera.width):
            raise ValueError(
                f"frame is {image.shape[1]}x{image.shape[0]} px but the camera is "
                f"{self.camera.width}x{self.camera.height}"
            )
        bev = cv2.remap(
            image, self._maps[0], self._maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0
        )
        if bev.ndim != 2:
            return np.asarray(cv2.cvtColor(bev, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
        if luma_levels == FULL_RANGE:
            return np.asarray(bev, dtype=np.uint8)
        return np.asarray(cv2.LUT(bev, level_table(luma_levels)), dtype=np.uint8)


@functools.lru_cache(maxsize=8)
def level_table(luma_levels: tuple[int, int]) -> npt.NDArray[np.uint8]:
    """A 256-entry table that maps luma with black and white at ``luma_levels`` to 0..255."""
    black, white = luma_levels
    if not 0 <= black < white <= 255:
        raise ValueError(f"luma levels need 0 <= black < white <= 255, got {luma_levels}")
    stretched = (np.arange(256.0) - black) * (255.0 / (white - black))
    return np.clip(np.round(stretched), 0, 255).astype(np.uint8)
