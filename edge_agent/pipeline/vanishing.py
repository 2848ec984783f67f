"""Mounting from the road itself: pitch and yaw from the vanishing point, height from lane width.

For frames without a calibration (public benchmark images, or a quick start before a scene
calibration), the notes' "cheap online variant" (§5.2, point 4): on a straight, flat road the lane
boundaries meet at the vanishing point (u0, v0) of the road direction, so with the intrinsics known or
assumed and roll taken as zero,

    pitch = atan((c_y − v0) / f_y),    yaw = atan((u0 − c_x) / f_x · cos(pitch)),

and the height follows from the lane width: the road's lateral scale is proportional to the height,
so ``h ← h · W_true / W_measured``.

The first estimate needs no camera at all: straight edge segments of the lower image (Canny and a
probabilistic Hough transform), slanted as lane lines, road edges and kerbs are, vote for the point
their extensions share (RANSAC over pairs, then least squares on the agreeing segments).  Vehicles
and buildings give mostly horizontal and vertical edges, which the slant test removes.  Then a few
rounds refine it with the lane boundaries themselves: the classical detector runs with the current
estimate, the near stretch of each boundary (up to ``x_line`` metres, where curvature is negligible)
is drawn into the image as a straight line, and those lines are intersected the same way.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from edge_agent.errors import ConfigError, check_range
from edge_agent.geo.camera import HFOV_RANGE_DEG, CameraModel
from edge_agent.pipeline.detect_classical import ClassicalConfig, ClassicalDetector
from edge_agent.pipeline.types import ParabolicBoundary

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class VanishingCalibration:
    camera: CameraModel
    vanishing_point: tuple[float, float]
    n_lines: int
    lane_width_m: float | None  # measured with the final camera


# Lane widths of real roads (narrow urban lanes to wide motorway lanes), as the scenario allows.
LANE_WIDTH_RANGE_M = (2.0, 6.0)


def guess_camera(width: int, height: int, hfov_deg: float = 60.0, height_m: float = 1.5) -> CameraModel:
    """The assumption without any calibration: square pixels, centred principal point, level camera."""
    check_range(hfov_deg, "horizontal field of view", HFOV_RANGE_DEG, "degrees")
    f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    return CameraModel(width, height, f, f, width / 2.0, height / 2.0, height_m, 0.0)


def _image_lines(camera: CameraModel, boundaries: list[ParabolicBoundary], x_line: float) -> list[FloatArray]:
    """(a, b, weight) of u = a·v + b for the near stretch of each boundary."""
    lines = []
    for bd in boundaries:
        x_hi = min(bd.x_max, x_line)
        if x_hi - bd.x_min < 4.0:
            continue
        xs = np.linspace(bd.x_min, x_hi, 12)
        px = camera.vehicle_to_image(np.column_stack([xs, bd.lateral(xs)]))
        if not np.isfinite(px).all() or np.ptp(px[:, 1]) < 5.0:
            continue
        a, b = np.polyfit(px[:, 1], px[:, 0], 1)
        lines.append(np.array([a, b, bd.confidence]))
    return lines


def intersect_lines(lines: Sequence[FloatArray], iterations: int = 3) -> tuple[tuple[float, float], int] | None:
    """Least-squares point closest to all lines u = a v + b (distance-weighted), trimming outliers.

    Returns the point and the number of lines that pass close to it.
    """
    arr = np.asarray(lines, dtype=np.float64).reshape(-1, 3)
    keep = np.ones(len(arr), dtype=bool)
    point = None
    for _ in range(iterations):
        if keep.sum() < 2 or np.ptp(arr[keep, 0]) < 1e-3:
            break
        a, b, w = arr[keep, 0], arr[keep, 1], arr[keep, 2]
        norm = np.sqrt(1.0 + a * a)
        design = np.column_stack([1.0 / norm, -a / norm]) * w[:, None]
        sol = np.linalg.lstsq(design, b / norm * w, rcond=None)[0]
        point = (float(sol[0]), float(sol[1]))
        dist = np.abs(arr[:, 1] + arr[:, 0] * point[1] - point[0]) / np.sqrt(1.0 + arr[:, 0] ** 2)
        cut = max(3.0 * float(np.median(dist[keep])), 2.0)
        keep = dist <= cut
    return None if point is None else (point, int(keep.sum()))


def edge_segments(image: npt.NDArray[np.uint8], min_slant_deg: float = 15.0, max_slant_deg: float = 75.0) -> FloatArray:
    """Slanted straight edge segments of the lower two thirds of a frame as lines (a, b, length)."""
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    h, w = grey.shape
    top = h // 3
    lower = cv2.GaussianBlur(grey[top:], (5, 5), 0)
    median = float(np.median(lower))
    edges = cv2.Canny(lower, max(10.0, 0.66 * median), min(255.0, 1.33 * median + 20.0))
    found = cv2.HoughLinesP(
        edges, 1, np.pi / 180, threshold=max(15, w // 40), minLineLength=max(15, w // 30), maxLineGap=5
    )
    if found is None:
        return np.zeros((0, 3))
    seg = np.asarray(found, dtype=np.float64).reshape(-1, 4)
    seg[:, [1, 3]] += top
    du, dv = seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]
    slant = np.degrees(np.arctan2(np.abs(dv), np.abs(du)))
    ok = (slant >= min_slant_deg) & (slant <= max_slant_deg)
    seg, du, dv = seg[ok], du[ok], dv[ok]
    a = du / dv
    b = seg[:, 0] - a * seg[:, 1]
    return np.column_stack([a, b, np.hypot(du, dv)])


def _segments_vanishing_point(
    segs: FloatArray, shape: tuple[int, ...], trials: int, tolerance_frac: float, rng: np.random.Generator
) -> tuple[tuple[float, float], int] | None:
    """RANSAC over segment pairs, then least squares on the segments that agree."""
    if len(segs) < 2:
        return None
    tol = tolerance_frac * shape[1]
    i, j = rng.integers(0, len(segs), (2, trials))
    a1, b1, a2, b2 = segs[i, 0], segs[i, 1], segs[j, 0], segs[j, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        v = (b2 - b1) / (a1 - a2)
    u = a1 * v + b1
    good = np.isfinite(v) & (np.abs(a1 - a2) > 0.05) & (v > 0) & (v < shape[0])
    if not good.any():
        return None
    u, v = u[good], v[good]
    norm = np.sqrt(1.0 + segs[:, 0] ** 2)
    dist = np.abs(segs[None, :, 1] + segs[None, :, 0] * v[:, None] - u[:, None]) / norm[None, :]
    score = ((dist < tol) * segs[None, :, 2]).sum(axis=1)
    agree = dist[int(np.argmax(score))] < tol
    return intersect_lines(list(segs[agree]))


def vanishing_point_from_edges(
    images: Sequence[npt.NDArray[np.uint8]],
    trials: int = 2000,
    tolerance_frac: float = 0.01,
    seed: int = 0,
    min_segments: int = 5,
) -> tuple[tuple[float, float], int] | None:
    """The point the frames' slanted edge segments point at, and how many segments agree.

    Each frame gets its own vanishing point (a curve moves it sideways, and one curved frame with many
    edges must not outvote the others); with three or more frames that have one (``min_segments``
    agreeing), the result is their median.  Otherwise all segments are pooled.
    """
    if not images:
        return None
    rng = np.random.default_rng(seed)
    per_frame = [edge_segments(im) for im in images]
    found = [_segments_vanishing_point(s, images[0].shape, trials, tolerance_frac, rng) for s in per_frame]
    points = [f for f in found if f is not None and f[1] >= min_segments]
    if len(points) >= 3:
        uv = np.array([p for p, _ in points])
        return (float(np.median(uv[:, 0])), float(np.median(uv[:, 1]))), sum(n for _, n in points)
    return _segments_vanishing_point(np.vstack(per_frame), images[0].shape, trials, tolerance_frac, rng)


def _host_lane_width(boundaries: list[ParabolicBoundary], x_ref: float = 10.0) -> list[float]:
    """The host lane's width (nearest boundary on each side), if both are seen and it is plausible."""
    ys = [float(b.lateral(x_ref)) for b in boundaries]
    left = [y for y in ys if y > 0]
    right = [y for y in ys if y < 0]
    if not left or not right:
        return []
    width = min(left) - max(right)
    return [width] if 2.0 <= width <= 5.5 else []


def with_vanishing_point(camera: CameraModel, u0: float, v0: float) -> CameraModel:
    """``camera`` turned so that the road's vanishing point is at pixel (u0, v0): pitch and yaw, roll 0."""
    pitch = math.atan((camera.cy - v0) / camera.fy)
    yaw = math.atan((u0 - camera.cx) / camera.fx * math.cos(pitch))
    return camera.with_changes(pitch_deg=math.degrees(pitch), yaw_deg=math.degrees(yaw), roll_deg=0.0)


@dataclass(frozen=True)
class VanishingOptions:
    lane_width_m: float | None = None  # real lane width: also estimate the height from it
    rounds: int = 0  # lane-boundary refinement rounds after the edge estimate
    min_lane_lines: int = 10  # boundary lines needed for a refinement to count
    start_pitches_deg: tuple[float, ...] = (-8.0, -4.0, 0.0, 4.0, 8.0)
    max_pitch_deg: float = 12.0
    max_yaw_deg: float = 6.0
    x_line: float = 25.0  # m: the near stretch of a boundary taken as straight
    detector: ClassicalConfig | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        if self.lane_width_m is not None:
            check_range(self.lane_width_m, "lane width", LANE_WIDTH_RANGE_M, "m")


def estimate_from_frames(
    images: Sequence[npt.NDArray[np.uint8]], initial: CameraModel, options: VanishingOptions | None = None
) -> VanishingCalibration:
    """Pitch and yaw of ``initial`` (and, with ``lane_width_m``, its height) re-estimated from frames.

    The edges' vanishing point comes first.  With ``rounds`` > 0 it is refined with lane boundaries,
    and the refinement is kept when at least ``min_lane_lines`` boundary lines agree (a long recording;
    a handful of frames gives too few).  Without an edge estimate the lane rounds start from each of
    ``start_pitches_deg`` instead, since a wrong starting pitch can lock onto clutter above the true
    horizon.  Results a dashboard camera cannot have (``|pitch| > max_pitch_deg``,
    ``|yaw| > max_yaw_deg``) are discarded.
    """
    opt = options or VanishingOptions()
    if not images:
        raise ConfigError("no frames to calibrate from")

    def plausible(r: VanishingCalibration | None) -> bool:
        return (
            r is not None and abs(r.camera.pitch_deg) <= opt.max_pitch_deg and abs(r.camera.yaw_deg) <= opt.max_yaw_deg
        )

    found: list[VanishingCalibration] = []
    edge_vp = vanishing_point_from_edges(images, seed=opt.seed)
    starts = [initial.with_changes(pitch_deg=p) for p in opt.start_pitches_deg]
    if edge_vp is not None:
        try:
            edge_cam = with_vanishing_point(initial, *edge_vp[0])
            found.append(VanishingCalibration(edge_cam, edge_vp[0], edge_vp[1], None))
            starts = [edge_cam]
        except ConfigError:
            pass
    if opt.rounds > 0 or not found:
        refined = [_refine_from(images, cam, opt) for cam in starts]
        good = [r for r in refined if r is not None and plausible(r) and r.n_lines >= opt.min_lane_lines]
        if good:
            found.insert(0, max(good, key=lambda r: r.n_lines))
    found = [r for r in found if plausible(r)]
    if not found:
        raise ConfigError("found no vanishing point of the road in these frames (need a straight, marked road)")
    best = found[0]
    if opt.lane_width_m is None:
        return best
    camera, measured = _height_from_lane_width(images, best.camera, opt.lane_width_m, opt)
    return VanishingCalibration(camera, best.vanishing_point, best.n_lines, measured)


def _confident(detector: ClassicalDetector, image: npt.NDArray[np.uint8], seed: int) -> list[ParabolicBoundary]:
    """The boundaries a calibration trusts: confidence 0.5 or more."""
    return [b for b in detector.detect(image, np.random.default_rng(seed)) if b.confidence >= 0.5]


def _scaled_to_lane_width(camera: CameraModel, lane_width_m: float, measured_m: float) -> CameraModel:
    """The road's lateral scale is proportional to the height: ``h ← h · W_true / W_measured``."""
    return camera.with_changes(height_m=float(np.clip(camera.height_m * lane_width_m / measured_m, 0.5, 5.0)))


def _height_from_lane_width(
    images: Sequence[npt.NDArray[np.uint8]],
    camera: CameraModel,
    lane_width_m: float,
    opt: VanishingOptions,
    max_rounds: int = 3,
    tolerance: float = 0.005,
) -> tuple[CameraModel, float | None]:
    """The height scaled until the host lane measures ``lane_width_m``, and the width the returned camera measures.

    Within 0.5 %: a height 1.5 % off (what a 2 % tolerance left on the simulator's drives) moves a
    boundary 5.5 m to the side by 8 cm, three times the detector's own error there.

    More than one round because the detector's own metric priors (the lane-width range, the minimum
    spacing of boundaries) judge the boundaries in the current camera's metres.  None when no frame
    shows both host boundaries: the height is then left as it was.
    """
    measured = _measured_lane_width(images, camera, opt)
    for _ in range(max_rounds):
        if measured is None or abs(measured / lane_width_m - 1.0) <= tolerance:
            break
        camera = _scaled_to_lane_width(camera, lane_width_m, measured)
        measured = _measured_lane_width(images, camera, opt)
    return camera, measured


def _measured_lane_width(
    images: Sequence[npt.NDArray[np.uint8]], camera: CameraModel, opt: VanishingOptions
) -> float | None:
    """The median host-lane width over the frames that show both host boundaries, in this camera's metres."""
    detector = ClassicalDetector(camera, opt.detector)
    widths = [w for image in images for w in _host_lane_width(_confident(detector, image, opt.seed))]
    return float(np.median(widths)) if widths else None


def _refine_from(
    images: Sequence[npt.NDArray[np.uint8]], camera: CameraModel, opt: VanishingOptions
) -> VanishingCalibration | None:
    result: VanishingCalibration | None = None
    for _ in range(max(opt.rounds, 1)):
        try:
            detector = ClassicalDetector(camera, opt.detector)
        except ConfigError:  # a camera that sees no road (a start pitch far off, a tiny image): start failed
            return result
        lines: list[FloatArray] = []
        widths: list[float] = []
        for image in images:
            found = _confident(detector, image, opt.seed)
            lines.extend(_image_lines(camera, found, opt.x_line))
            widths.extend(_host_lane_width(found))
        hit = intersect_lines(lines)
        if hit is None:
            break
        point, n_lines = hit
        measured = float(np.median(widths)) if widths else None
        try:
            camera = with_vanishing_point(camera, *point)
            if opt.lane_width_m is not None and measured is not None:
                camera = _scaled_to_lane_width(camera, opt.lane_width_m, measured)
        except ConfigError:  # a vanishing point that no plausible camera has: this start failed
            return result
        result = VanishingCalibration(camera, point, n_lines, measured)
    return result
