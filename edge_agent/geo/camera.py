"""The one camera model of the project: vehicle frame <-> image, for a flat road.

Conventions are those of CONTRACT §4 (MATLAB ``monoCamera``): the vehicle frame has x forward,
y left, z up, its origin on the road directly below the optical centre, which sits ``height_m``
above the road.  The camera body is rotated by yaw (about z, > 0 turns left), then pitch (about
the body's y, > 0 tilts the optical axis down), then roll (about the optical axis, > 0 moves the
right side down).  Pixel (0, 0) is the top-left corner; ``dist`` is OpenCV's
(k1, k2, p1, p2, k3) model.

The simulator renders with this module and the perception pipeline projects with it, so a ground
point rendered at a pixel comes back to the same ground point (pinned by ``camera_vectors``).

Pure numpy: arrays in, arrays out, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from edge_agent.errors import ConfigError

FloatArray = npt.NDArray[np.float64]

# Camera-body axes (x fwd, y left, z up) expressed in OpenCV camera axes (x right, y down, z fwd).
_BODY_TO_CV = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


IMAGE_SIDE_RANGE_PX = (16, 16384)  # width and height a camera (and calibrate scene's --size) may have
# A focal length of more than this many image sides is a field of view under 2·atan(1/100) ≈ 1.15°:
# no road camera has one (a long telephoto is ~10°), and past it projections overflow (fx 1e308).
MAX_FOCAL_PER_SIDE = 50.0
# A field of view outside this is no lens a road camera has (an assumed one, or one estimated from a
# scene): the focal length would put the road outside the frame, or divide by zero at 0° and 180°.
HFOV_RANGE_DEG = (10.0, 170.0)


class CameraConfigError(ConfigError, ValueError):
    """A camera description with missing or physically impossible values."""


def _rot_x(a: float) -> FloatArray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_y(a: float) -> FloatArray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(a: float) -> FloatArray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics, distortion and mounting of a front camera (the contents of ``camera.json``)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    height_m: float
    pitch_deg: float
    yaw_deg: float = 0.0
    roll_deg: float = 0.0
    dist: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    fps: float = 30.0
    _cache: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        # Types first: the range checks below would raise TypeError on a string or None.
        problems = self._type_problems()
        if not problems:
            problems = self._range_problems()
        if problems:
            raise CameraConfigError("; ".join(problems))

    def _type_problems(self) -> list[str]:
        problems: list[str] = []
        if not all(isinstance(v, int) for v in (self.width, self.height)):
            problems.append("width and height must be integers")
        elif not all(IMAGE_SIDE_RANGE_PX[0] <= v <= IMAGE_SIDE_RANGE_PX[1] for v in (self.width, self.height)):
            lo, hi = IMAGE_SIDE_RANGE_PX
            problems.append(f"image size {self.width}x{self.height} is outside {lo}..{hi} px")
        for name in ("fx", "fy", "cx", "cy", "height_m", "pitch_deg", "yaw_deg", "roll_deg", "fps"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                problems.append(f"{name} must be a finite number, got {value!r}")
        return problems

    def _range_problems(self) -> list[str]:
        problems: list[str] = []
        if len(self.dist) != 5 or not all(math.isfinite(float(d)) for d in self.dist):
            problems.append("dist must be five finite numbers [k1, k2, p1, p2, k3]")
        if not (self.fx > 0 and self.fy > 0):
            problems.append(f"focal lengths must be positive (fx={self.fx}, fy={self.fy})")
        elif max(self.fx, self.fy) > MAX_FOCAL_PER_SIDE * max(self.width, self.height):
            problems.append(
                f"focal lengths fx={self.fx:g}, fy={self.fy:g} exceed {MAX_FOCAL_PER_SIDE:g} times the image's "
                f"larger side ({max(self.width, self.height)} px): a field of view under 1.2 degrees"
            )
        if not (0.0 <= self.cx <= self.width and 0.0 <= self.cy <= self.height):
            problems.append(f"principal point ({self.cx}, {self.cy}) lies outside the image")
        if not (0.2 <= self.height_m <= 10.0):
            problems.append(f"height_m={self.height_m} is not a plausible mounting height (0.2..10 m)")
        for name, lo, hi in (("pitch_deg", -45.0, 60.0), ("yaw_deg", -45.0, 45.0), ("roll_deg", -45.0, 45.0)):
            if not (lo < getattr(self, name) < hi):
                problems.append(f"{name}={getattr(self, name)} is outside ({lo:g}, {hi:g})")
        if not (0.0 < self.fps <= 1000.0):
            problems.append(f"fps={self.fps} is outside (0, 1000]")
        return problems

    # ------------------------------------------------------------------ construction / files
    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CameraModel:
        """Build from the CONTRACT §4 JSON object; unknown or missing keys are errors."""
        required = {"width", "height", "fx", "fy", "cx", "cy", "height_m", "pitch_deg"}
        optional = {"yaw_deg", "roll_deg", "dist", "fps"}
        if not isinstance(data, dict):
            raise CameraConfigError("camera file must hold a JSON object")
        missing = sorted(required - data.keys())
        unknown = sorted(data.keys() - required - optional)
        if missing:
            raise CameraConfigError(f"camera file lacks {', '.join(missing)}")
        if unknown:
            raise CameraConfigError(f"camera file has unknown keys {', '.join(unknown)}")
        dist = data.get("dist", [0.0] * 5)
        if not isinstance(dist, list) or len(dist) != 5:
            raise CameraConfigError("dist must be a list of five numbers [k1, k2, p1, p2, k3]")
        try:
            return cls(
                width=_as_int(data["width"], "width"),
                height=_as_int(data["height"], "height"),
                fx=_as_float(data["fx"], "fx"),
                fy=_as_float(data["fy"], "fy"),
                cx=_as_float(data["cx"], "cx"),
                cy=_as_float(data["cy"], "cy"),
                height_m=_as_float(data["height_m"], "height_m"),
                pitch_deg=_as_float(data["pitch_deg"], "pitch_deg"),
                yaw_deg=_as_float(data.get("yaw_deg", 0.0), "yaw_deg"),
                roll_deg=_as_float(data.get("roll_deg", 0.0), "roll_deg"),
                dist=tuple(_as_float(d, "dist") for d in dist),  # type: ignore[arg-type]
                fps=_as_float(data.get("fps", 30.0), "fps"),
            )
        except (TypeError, ValueError) as exc:
            if isinstance(exc, CameraConfigError):
                raise
            raise CameraConfigError(str(exc)) from exc

    def to_dict(self) -> dict[str, Any]:
        """The CONTRACT §4 JSON object."""
        return {
            "width": self.width,
            "height": self.height,
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "dist": list(self.dist),
            "height_m": self.height_m,
            "pitch_deg": self.pitch_deg,
            "yaw_deg": self.yaw_deg,
            "roll_deg": self.roll_deg,
            "fps": self.fps,
        }

    def with_changes(self, **changes: Any) -> CameraModel:
        """A copy with some fields replaced (e.g. a mounting error, or a scaled image)."""
        return replace(self, **changes)

    def scaled(self, factor: float) -> CameraModel:
        """The same camera for an image resized by ``factor`` (intrinsics scale, mounting does not)."""
        return replace(
            self,
            width=round(self.width * factor),
            height=round(self.height * factor),
            fx=self.fx * factor,
            fy=self.fy * factor,
            cx=self.cx * factor,
            cy=self.cy * factor,
        )

    # ------------------------------------------------------------------ matrices
    @property
    def K(self) -> FloatArray:
        """3x3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def has_distortion(self) -> bool:
        return any(abs(d) > 0.0 for d in self.dist)

    @property
    def rotation_vehicle_from_body(self) -> FloatArray:
        """R such that a direction in camera-body axes maps to vehicle axes (yaw, then pitch, then roll)."""
        cached = self._cache.get("R_vb")
        if cached is None:
            cached = (
                _rot_z(math.radians(self.yaw_deg))
                @ _rot_y(math.radians(self.pitch_deg))
                @ _rot_x(math.radians(self.roll_deg))
            )
            self._cache["R_vb"] = cached
        return np.asarray(cached)

    @property
    def rotation_cv_from_vehicle(self) -> FloatArray:
        """Rotation taking vehicle-frame directions to OpenCV camera axes."""
        return np.asarray(_BODY_TO_CV @ self.rotation_vehicle_from_body.T)

    @property
    def centre(self) -> FloatArray:
        """Optical centre in the vehicle frame."""
        return np.array([0.0, 0.0, self.height_m])

    @property
    def ground_homography(self) -> FloatArray:
        """H mapping road points [x, y, 1] (vehicle frame, z = 0) to homogeneous pixels, no distortion."""
        cached = self._cache.get("H")
        if cached is None:
            m = self.rotation_cv_from_vehicle
            cached = self.K @ np.column_stack([m[:, 0], m[:, 1], -m @ self.centre])
            self._cache["H"] = cached
        return np.asarray(cached)

    def horizon_row(self, u: float | None = None) -> float:
        """Image row of the horizon at column ``u`` (the centre column by default), without distortion."""
        u = self.cx if u is None else u
        # The horizon is the image of directions with zero vehicle z: solve for v at column u.
        m = self.rotation_cv_from_vehicle
        up = m @ np.array([0.0, 0.0, 1.0])  # vehicle "up" in camera axes: the horizon line's normal
        # A pixel ray r = K^-1 [u, v, 1] is horizontal when up . r = 0.
        xn = (u - self.cx) / self.fx
        if abs(up[1]) < 1e-12:
            return math.inf
        yn = -(up[0] * xn + up[2]) / up[1]
        return float(self.cy + self.fy * yn)

    # ------------------------------------------------------------------ projections
    def vehicle_to_image(self, points: npt.ArrayLike) -> FloatArray:
        """Project vehicle-frame points (N, 2) on the road or (N, 3) anywhere to pixels (N, 2).

        Points behind the camera come back as NaN.
        """
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] not in (2, 3):
            raise ValueError(f"expected (N, 2) or (N, 3) points, got shape {pts.shape}")
        if pts.shape[1] == 2:
            pts = np.column_stack([pts, np.zeros(len(pts))])
        cam = (pts - self.centre) @ self.rotation_cv_from_vehicle.T
        z = cam[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xn = cam[:, 0] / z
            yn = cam[:, 1] / z
        bad = ~(z > 1e-6)
        xn[bad] = np.nan
        yn[bad] = np.nan
        if self.has_distortion:
            xn, yn = distort_normalised(xn, yn, self.dist)
        return np.column_stack([self.fx * xn + self.cx, self.fy * yn + self.cy])

    def image_to_vehicle(self, pixels: npt.ArrayLike) -> FloatArray:
        """Map pixels (N, 2) to road points (N, 2) in the vehicle frame; NaN above the horizon."""
        px = np.asarray(pixels, dtype=np.float64)
        if px.ndim != 2 or px.shape[1] != 2:
            raise ValueError(f"expected (N, 2) pixels, got shape {px.shape}")
        xn = (px[:, 0] - self.cx) / self.fx
        yn = (px[:, 1] - self.cy) / self.fy
        if self.has_distortion:
            xn, yn = undistort_normalised(xn, yn, self.dist)
        rays_cv = np.column_stack([xn, yn, np.ones(len(px))])
        rays_v = rays_cv @ self.rotation_cv_from_vehicle  # (R^T r)^T = r^T R
        dz = rays_v[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -self.height_m / dz
        t[~(dz < -1e-9)] = np.nan
        return np.column_stack([t * rays_v[:, 0], t * rays_v[:, 1]])

    def undistort_pixels(self, pixels: npt.ArrayLike) -> FloatArray:
        """Pixels of an ideal pinhole camera with the same K (identity when ``dist`` is zero)."""
        px = np.asarray(pixels, dtype=np.float64)
        if not self.has_distortion:
            return px.copy()
        xn, yn = undistort_normalised((px[:, 0] - self.cx) / self.fx, (px[:, 1] - self.cy) / self.fy, self.dist)
        return np.column_stack([self.fx * xn + self.cx, self.fy * yn + self.cy])

    def pixels_per_metre_lateral(self, rows: npt.ArrayLike) -> FloatArray:
        """Approximate image width in pixels of 1 m across the road at each image row (no distortion).

        Used to size marking filters per row; NaN at and above the horizon.
        """
        v = np.asarray(rows, dtype=np.float64)
        u = np.full_like(v, self.cx)
        ground = self.image_to_vehicle(np.column_stack([u, v]))
        left = ground.copy()
        left[:, 1] += 0.5
        right = ground.copy()
        right[:, 1] -= 0.5
        pl = self.vehicle_to_image(left)
        pr = self.vehicle_to_image(right)
        return np.asarray(np.hypot(*(pr - pl).T))


def distort_normalised(
    xn: FloatArray, yn: FloatArray, dist: tuple[float, float, float, float, float]
) -> tuple[FloatArray, FloatArray]:
    """OpenCV's radial-tangential model applied to normalised image coordinates."""
    k1, k2, p1, p2, k3 = dist
    r2 = xn * xn + yn * yn
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = xn * radial + 2.0 * p1 * xn * yn + p2 * (r2 + 2.0 * xn * xn)
    yd = yn * radial + p1 * (r2 + 2.0 * yn * yn) + 2.0 * p2 * xn * yn
    return xd, yd


def undistort_normalised(
    xd: FloatArray, yd: FloatArray, dist: tuple[float, float, float, float, float], iterations: int = 20
) -> tuple[FloatArray, FloatArray]:
    """Invert :func:`distort_normalised` by fixed-point iteration (as ``cv2.undistortPoints`` does)."""
    k1, k2, p1, p2, k3 = dist
    x = xd.copy()
    y = yd.copy()
    for _ in range(iterations):
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        x = (xd - dx) / radial
        y = (yd - dy) / radial
    return x, y


def _as_float(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise CameraConfigError(f"{name} must be a number, got {value!r}")
    return float(value)


def _as_int(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or float(value) != int(value):
        raise CameraConfigError(f"{name} must be an integer, got {value!r}")
    return int(value)
