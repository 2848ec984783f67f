"""Camera mounting from a road scene, as MATLAB's ``estimateMonoCameraFromScene`` (notes §5.2).

Input: the pixel corners of a trapezoid that is the image of a rectangle on a flat road, aligned with
the lane (for example the inner edges of two lane lines over one marker length), with its real width
(across the road) and length (along it); the thesis used 3.65 m and 4.0 m.  Output: pitch, yaw, roll
and height, and the focal length too when it is not given.

1. The rectangle in a local ground frame (x along the road, y to the left, z up; origin at its near
   right corner) and the homography ``Hh`` from it to the (undistorted) pixels.
2. Unknown focal length (square pixels, principal point at the image centre): with
   ``g_k = (h_1k − c_x h_3k, h_2k − c_y h_3k, h_3k)``, the rotation's first two columns must be orthogonal
   and of equal norm, two equations linear in ``1/f²``, solved together by least squares.  (Either
   alone is degenerate in some poses: orthogonality when yaw and roll are zero.)
3. Known K: ``B = K⁻¹ Hh``, scale ``λ = 1/‖b1‖`` with the sign that puts the rectangle in front,
   rotation from ``λ b1, λ b2`` and their cross product (nearest rotation by SVD), camera centre
   ``−Rᵀ λ b3``, whose z is the height.  The body rotation gives yaw, pitch and roll in the conventions
   of :class:`CameraModel` (yaw about z, then pitch, then roll).  Yaw is relative to the rectangle's long
   side: the car is assumed aligned with the lane.
4. The closed form spreads corner noise unevenly (it trusts the homography's first column most), so it
   only starts a least-squares refinement of the reprojection error over the angles, the height, the
   rectangle's position (and the focal length when unknown), ``scipy.optimize.least_squares``.
5. The result is refused when it cannot be the camera: corners that no rectangle of the given size
   reprojects onto (RMS beyond ``MAX_REPROJECTION_FRAC`` of the image diagonal: clicks are off by a few
   pixels, a wrong ``--width`` by tens), or an estimated focal length outside ``HFOV_RANGE_DEG``.
   Wrong sizes that the focal length can absorb are not detectable from four corners alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares

from edge_agent.errors import ConfigError
from edge_agent.geo.camera import HFOV_RANGE_DEG, IMAGE_SIDE_RANGE_PX, CameraConfigError, CameraModel

FloatArray = npt.NDArray[np.float64]
MAX_REPROJECTION_FRAC = 0.005  # of the image diagonal: 12 px at 1920x1440
_BODY_TO_CV = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


@dataclass(frozen=True)
class SceneCalibration:
    camera: CameraModel
    reprojection_px: float  # RMS distance of the trapezoid corners to the calibrated camera's projection


def order_trapezoid(corners: npt.ArrayLike) -> FloatArray:
    """Corners as [near-right, near-left, far-left, far-right] whatever order they came in."""
    pts = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
    if pts.shape != (4, 2) or not np.isfinite(pts).all():
        raise ConfigError("a trapezoid needs four finite pixel corners [u, v]")
    by_row = pts[np.argsort(-pts[:, 1])]  # nearest (lowest in the image) first
    near = by_row[:2][np.argsort(by_row[:2, 0])]  # left, right
    far = by_row[2:][np.argsort(by_row[2:, 0])]
    if far[0, 0] >= far[1, 0] or near[0, 0] >= near[1, 0]:
        raise ConfigError("trapezoid corners coincide")
    return np.array([near[1], near[0], far[0], far[1]])


def _focal_from_homography(hh: FloatArray, cx: float, cy: float, scale: float) -> float:
    """Closed-form focal length; the image width (a 53° field of view) when the rectangle cannot tell.

    Either way the least-squares refinement then adjusts it against the corners.
    """
    g = np.vstack([hh[0] - cx * hh[2], hh[1] - cy * hh[2], hh[2]])
    g1, g2 = g[:, 0], g[:, 1]
    # Unknown u = (scale / f)²; each equation a·u + b = 0.  Not normalised: an equation that is nearly
    # degenerate for this pose (orthogonality at zero yaw and roll) has small coefficients, so its
    # noise weighs little.
    eqs = [
        ((g1[0] * g2[0] + g1[1] * g2[1]) / scale**2, g1[2] * g2[2]),
        ((g1[0] ** 2 + g1[1] ** 2 - g2[0] ** 2 - g2[1] ** 2) / scale**2, g1[2] ** 2 - g2[2] ** 2),
    ]
    den = sum(a * a for a, _ in eqs)
    u = -sum(a * b for a, b in eqs) / den if den > 0 else -1.0
    f = scale / math.sqrt(u) if u > 0 else scale
    return f if 0.2 * scale < f < 5.0 * scale else scale


def _pose_from_homography(hh: FloatArray, k: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Rotation (ground → OpenCV camera axes) and camera centre in the ground frame."""
    b = np.linalg.solve(k, hh)
    lam = 1.0 / np.linalg.norm(b[:, 0])
    if lam * b[2, 2] < 0:  # the rectangle's origin must have positive depth
        lam = -lam
    r1, r2 = lam * b[:, 0], lam * b[:, 1]
    r = np.column_stack([r1, r2, np.cross(r1, r2)])
    u, _, vt = np.linalg.svd(r)
    r = u @ vt
    if np.linalg.det(r) < 0:
        r = u @ np.diag([1.0, 1.0, -1.0]) @ vt
    t = lam * b[:, 2]
    return r, -r.T @ t


def estimate_camera_from_scene(
    trapezoid_px: npt.ArrayLike,
    rectangle_width: float,
    rectangle_length: float,
    image_size: tuple[int, int],
    *,
    intrinsics: CameraModel | None = None,
    fps: float = 30.0,
) -> SceneCalibration:
    """Mounting (and focal length, without ``intrinsics``) from one road rectangle; ``image_size`` is (w, h).

    With ``intrinsics`` its fx, fy, cx, cy and distortion are used (the corners are undistorted first)
    and only the mounting is estimated.
    """
    if not (rectangle_width > 0 and rectangle_length > 0):
        raise ConfigError("rectangle width and length must be positive (metres)")
    width, height = image_size
    # Before the estimate: a degenerate size gives a singular homography, not an impossible camera.
    lo, hi = IMAGE_SIDE_RANGE_PX
    if not (lo <= width <= hi and lo <= height <= hi):
        raise ConfigError(f"image size {width}x{height} is outside {lo}..{hi} px")
    observed = order_trapezoid(trapezoid_px)
    corners = observed
    if intrinsics is not None:
        if (intrinsics.width, intrinsics.height) != (width, height):
            raise ConfigError(
                f"the camera file is {intrinsics.width}x{intrinsics.height} px but the image is {width}x{height}"
            )
        corners = intrinsics.undistort_pixels(corners)
    rect = np.array([[0.0, 0.0], [0.0, rectangle_width], [rectangle_length, rectangle_width], [rectangle_length, 0.0]])
    hh = cv2.getPerspectiveTransform(rect.astype(np.float32), corners.astype(np.float32)).astype(np.float64)
    if intrinsics is None:
        cx, cy = width / 2.0, height / 2.0
        f = _focal_from_homography(hh, cx, cy, float(width))
        fx = fy = f
        dist: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    else:
        fx, fy, cx, cy, dist = intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy, intrinsics.dist
    k = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    r, centre = _pose_from_homography(hh, k)
    r_vb = r.T @ _BODY_TO_CV  # body axes in the ground frame: R_vb = Rz(yaw) Ry(pitch) Rx(roll)
    yaw = math.degrees(math.atan2(r_vb[1, 0], r_vb[0, 0]))
    pitch = math.degrees(-math.asin(float(np.clip(r_vb[2, 0], -1.0, 1.0))))
    roll = math.degrees(math.atan2(r_vb[2, 1], r_vb[2, 2]))
    try:
        camera = CameraModel(
            width=width, height=height, fx=float(fx), fy=float(fy), cx=float(cx), cy=float(cy),
            height_m=float(centre[2]), pitch_deg=pitch, yaw_deg=yaw, roll_deg=roll, dist=dist, fps=fps,
        )  # fmt: skip
    except CameraConfigError as exc:
        raise ConfigError(f"the trapezoid gives an impossible camera: {exc}") from exc
    return _refine(camera, rect, centre[:2], observed, refine_focal=intrinsics is None)


def _refine(
    camera: CameraModel, rect: FloatArray, origin: FloatArray, observed: FloatArray, refine_focal: bool
) -> SceneCalibration:
    """Least-squares reprojection refinement; the vehicle frame's origin is below the camera."""

    def build(p: FloatArray) -> CameraModel:
        f = float(p[6]) if refine_focal else camera.fx
        return camera.with_changes(
            pitch_deg=float(p[0]), yaw_deg=float(p[1]), roll_deg=float(p[2]), height_m=float(p[3]),
            fx=f, fy=f if refine_focal else camera.fy,
        )  # fmt: skip

    def residual(p: FloatArray) -> FloatArray:
        try:
            cam = build(p)
        except CameraConfigError:
            return np.full(observed.size, 1e6)
        px = cam.vehicle_to_image(rect - p[4:6])
        return np.asarray(np.nan_to_num((px - observed).ravel(), nan=1e6))

    start = [camera.pitch_deg, camera.yaw_deg, camera.roll_deg, camera.height_m, origin[0], origin[1]]
    if refine_focal:
        start.append(camera.fx)
    sol = least_squares(residual, np.asarray(start, dtype=np.float64), x_scale="jac")
    refined = build(sol.x)
    err = float(np.sqrt(np.mean(np.sum(residual(sol.x).reshape(-1, 2) ** 2, axis=1))))
    limit = MAX_REPROJECTION_FRAC * math.hypot(camera.width, camera.height)
    if err > limit:
        raise ConfigError(
            f"the corners do not fit a rectangle of that size on a flat road: the best camera reprojects "
            f"them {err:.1f} px RMS away (limit {limit:.1f} px); check the rectangle's width and length "
            "and that the corners are one rectangle's"
        )
    if refine_focal:
        hfov = math.degrees(2.0 * math.atan2(camera.width / 2.0, refined.fx))
        lo, hi = HFOV_RANGE_DEG
        if not lo <= hfov <= hi:
            raise ConfigError(
                f"the corners give a focal length of {refined.fx:.0f} px, a horizontal field of view of "
                f"{hfov:.1f} degrees (outside {lo:g}..{hi:g}); check the rectangle's width and length"
            )
    return SceneCalibration(refined, err)
