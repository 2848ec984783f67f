"""`edge-agent calibrate scene|chessboard|vanishing`: write a camera.json (CONTRACT §4).

- ``scene``: mounting (pitch, yaw, roll, height) and, unless given, the focal length from the pixel
  corners of a road rectangle of known size (MATLAB's ``estimateMonoCameraFromScene``; the thesis used
  a lane width of 3.65 m and a marker length of 4.0 m).
- ``chessboard``: intrinsics and distortion from photos of a printed chessboard (OpenCV).
- ``vanishing``: pitch and yaw from the road's vanishing point in a few frames, with assumed intrinsics.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="method", required=True, metavar="METHOD")
    scene = sub.add_parser(
        "scene",
        help="mounting (and focal length) from a road rectangle of known size",
        description="Pitch, yaw, roll and height (and the focal length when neither --camera nor "
        "--fx gives it) from the four pixel corners of a rectangle on a flat road, aligned "
        "with the lane; the car is assumed parallel to the lane.",
    )
    scene.add_argument(
        "--corners",
        required=True,
        metavar="U,V U,V U,V U,V",
        help="the four trapezoid corners in pixels, any order, e.g. '700,900 1220,900 1010,760 905,760'",
    )
    scene.add_argument("--width", type=float, default=3.65, help="real width across the road, m (default 3.65)")
    scene.add_argument("--length", type=float, default=4.0, help="real length along the road, m (default 4.0)")
    size = scene.add_mutually_exclusive_group(required=True)
    size.add_argument("--image", metavar="IMG", help="a frame of the camera (for its size)")
    size.add_argument("--size", metavar="WxH", help="the image size, e.g. 1920x1440")
    scene.add_argument("--camera", metavar="C.json", help="known intrinsics and distortion (e.g. from chessboard)")
    scene.add_argument("--fx", type=float, help="known focal length in pixels (square pixels, centred principal point)")
    scene.add_argument("--fps", type=float, default=30.0, help="frame rate to record in the camera file")
    scene.add_argument("--out", required=True, metavar="camera.json", help="where to write the camera file")

    board = sub.add_parser(
        "chessboard",
        help="intrinsics and distortion from chessboard photos",
        description="Intrinsics and lens distortion (k1, k2, p1, p2, k3) from photos of a "
        "printed chessboard. The mounting is copied from --base, else from --height-m/--pitch-deg.",
    )
    board.add_argument("photos", nargs="+", metavar="PHOTO", help="chessboard photos (one image size)")
    board.add_argument("--pattern", default="9x6", help="inner corners per row x per column (default 9x6)")
    board.add_argument("--base", metavar="C.json", help="take the mounting (height, angles, fps) from this file")
    board.add_argument("--height-m", type=float, default=1.35, help="mounting height without --base (default 1.35)")
    board.add_argument("--pitch-deg", type=float, default=0.0, help="pitch without --base (default 0)")
    board.add_argument("--fps", type=float, default=30.0, help="frame rate without --base (default 30)")
    board.add_argument("--out", required=True, metavar="camera.json", help="where to write the camera file")

    van = sub.add_parser(
        "vanishing",
        help="pitch and yaw from the road's vanishing point",
        description="Pitch and yaw from the vanishing point of the road's edges in frames of "
        "a straight road; intrinsics from --camera, or assumed from --hfov; roll is taken as 0.",
    )
    van.add_argument(
        "frames",
        nargs="+",
        metavar="IMAGE|VIDEO",
        help="frames of one camera on a straight, marked road: images, or one video (see --samples)",
    )
    van.add_argument(
        "--samples", type=int, default=30, help="frames taken from a video, spread evenly over it, 1..300 (default 30)"
    )
    van.add_argument("--camera", metavar="C.json", help="known intrinsics (and height); else --hfov and --height-m")
    van.add_argument(
        "--hfov", type=float, default=60.0, help="assumed horizontal field of view, 10..170 degrees (default 60)"
    )
    van.add_argument("--height-m", type=float, default=1.5, help="assumed mounting height, m")
    van.add_argument("--lane-width", type=float, help="real lane width, 2..6 m: also estimate the height from it")
    van.add_argument("--out", required=True, metavar="camera.json", help="where to write the camera file")


def _parse_corners(text: str) -> list[list[float]]:
    from edge_agent.errors import ConfigError

    try:
        pts = [[float(v) for v in pair.split(",")] for pair in text.replace(";", " ").split()]
    except ValueError:
        pts = []
    if len(pts) != 4 or any(len(p) != 2 for p in pts):
        raise ConfigError(f"--corners needs four 'u,v' pairs, got {text!r}")
    return pts


def _parse_size(text: str, option: str, example: str) -> tuple[int, int]:
    from edge_agent.errors import ConfigError

    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ConfigError(f"{option} must look like {example}, got {text!r}") from None
    if w < 1 or h < 1:
        raise ConfigError(f"{option} needs a positive width and height, got {text!r}")
    return w, h


def _scene(args: argparse.Namespace) -> int:
    from edge_agent.commands._perception_io import read_image, write_json
    from edge_agent.errors import ConfigError
    from edge_agent.geo.camera import CameraModel
    from edge_agent.pipeline.scene_calibration import estimate_camera_from_scene
    from edge_agent.sources.camera_file import read_camera

    if args.image:
        image = read_image(args.image)
        size = (image.shape[1], image.shape[0])
    else:
        size = _parse_size(args.size, "--size", "1920x1440")
    intrinsics = read_camera(args.camera) if args.camera else None
    if args.fx is not None:
        if intrinsics is not None:
            raise ConfigError("give either --camera or --fx, not both")
        w, h = size
        intrinsics = CameraModel(w, h, args.fx, args.fx, w / 2.0, h / 2.0, 1.5, 0.0)
    result = estimate_camera_from_scene(
        _parse_corners(args.corners), args.width, args.length, size, intrinsics=intrinsics, fps=args.fps
    )
    cam = result.camera
    write_json(args.out, cam.to_dict())
    print(
        f"wrote {args.out}: fx {cam.fx:.1f} px, height {cam.height_m:.3f} m, pitch {cam.pitch_deg:.3f}°, "
        f"yaw {cam.yaw_deg:.3f}°, roll {cam.roll_deg:.3f}°; corner reprojection {result.reprojection_px:.2f} px"
    )
    return 0


def _chessboard(args: argparse.Namespace) -> int:
    from edge_agent.commands._perception_io import read_image, write_json
    from edge_agent.geo.camera import CameraModel
    from edge_agent.pipeline.chessboard import calibrate_chessboard
    from edge_agent.sources.camera_file import read_camera

    pattern = _parse_size(args.pattern, "--pattern", "9x6")
    photos = [read_image(p) for p in args.photos]
    result = calibrate_chessboard(photos, pattern)
    base: Any = read_camera(args.base) if args.base else None
    mount = (
        {"height_m": base.height_m, "pitch_deg": base.pitch_deg, "yaw_deg": base.yaw_deg,
         "roll_deg": base.roll_deg, "fps": base.fps}
        if base is not None
        else {"height_m": args.height_m, "pitch_deg": args.pitch_deg, "fps": args.fps}
    )  # fmt: skip
    cam = CameraModel(
        result.width, result.height, result.fx, result.fy, result.cx, result.cy, dist=result.dist, **mount
    )
    write_json(args.out, cam.to_dict())
    for label, idx in (("board not found", result.not_found), ("another image size", result.wrong_size)):
        if idx:
            print(f"skipped ({label}): {', '.join(args.photos[i] for i in idx)}", file=sys.stderr)
    print(
        f"wrote {args.out}: {len(result.used)} photos, RMS reprojection error {result.rms_px:.3f} px, "
        f"fx {result.fx:.1f}, fy {result.fy:.1f}, cx {result.cx:.1f}, cy {result.cy:.1f}, "
        f"dist {', '.join(f'{d:.4f}' for d in result.dist)}"
    )
    if base is None:
        print(
            f"mounting not calibrated: height {args.height_m} m, pitch {args.pitch_deg}° written as given; "
            "run 'edge-agent calibrate scene --camera' on a road frame next",
            file=sys.stderr,
        )
    return 0


def _vanishing_frames(args: argparse.Namespace) -> tuple[list[Any], float | None]:
    """The frames to calibrate from: the images, all of one size, or ``--samples`` frames of one video;
    and the seconds of video they span (None for images)."""
    from edge_agent.commands._perception_io import read_image
    from edge_agent.errors import ConfigError, check_range
    from edge_agent.sources.video import VideoSource, is_video_path

    check_range(args.samples, "--samples", (1, 300))  # all held at once: 300 frames of 1080p are 1.9 GB
    if any(is_video_path(p) for p in args.frames):
        if len(args.frames) > 1:
            raise ConfigError(f"give one video or images, not both or several videos (got {', '.join(args.frames)})")
        video = VideoSource(args.frames[0])
        sampled = video.sample(args.samples)
        print(f"{len(sampled)} frames of {args.frames[0]} (frames {sampled[0][0]}..{sampled[-1][0]})")
        return [image for _, image in sampled], sampled[-1][0] / video.fps
    frames = [read_image(p) for p in args.frames]
    h, w = frames[0].shape[:2]
    for path, frame in zip(args.frames, frames, strict=True):
        if frame.shape[:2] != (h, w):
            raise ConfigError(f"image {path} is {frame.shape[1]}x{frame.shape[0]} px, the first is {w}x{h}")
    return frames, None


def _vanishing(args: argparse.Namespace) -> int:
    from edge_agent.commands._perception_io import write_json
    from edge_agent.errors import ConfigError, check_range
    from edge_agent.geo.camera import HFOV_RANGE_DEG
    from edge_agent.pipeline.vanishing import LANE_WIDTH_RANGE_M, VanishingOptions, estimate_from_frames, guess_camera
    from edge_agent.sources.camera_file import read_camera

    check_range(args.hfov, "--hfov", HFOV_RANGE_DEG, "degrees")
    if args.lane_width is not None:
        check_range(args.lane_width, "--lane-width", LANE_WIDTH_RANGE_M, "m")
    frames, seconds = _vanishing_frames(args)
    h, w = frames[0].shape[:2]
    initial = read_camera(args.camera) if args.camera else guess_camera(w, h, args.hfov, args.height_m)
    if (initial.width, initial.height) != (w, h):
        raise ConfigError(f"the camera file describes {initial.width}x{initial.height} px, the frames are {w}x{h}")
    result = estimate_from_frames(frames, initial, VanishingOptions(lane_width_m=args.lane_width))
    cam, yaw = result.camera, None
    if seconds is not None:  # a drive: its host lines' heading corrects the yaw that curves bias
        from edge_agent.pipeline.detect_classical import ClassicalConfig
        from edge_agent.sources.mounting import yaw_from_headings

        cam, yaw = yaw_from_headings(frames, cam, ClassicalConfig(), seconds)
    write_json(args.out, cam.to_dict())
    u0, v0 = result.vanishing_point
    print(
        f"wrote {args.out}: vanishing point ({u0:.1f}, {v0:.1f}) from {result.n_lines} lines; "
        f"pitch {cam.pitch_deg:.2f}°, yaw {cam.yaw_deg:.2f}°, height {cam.height_m:.2f} m, fx {cam.fx:.1f} px"
        + ("" if yaw is None else f"; {yaw}")
    )
    if args.lane_width is not None:
        if result.lane_width_m is None:
            print("height not scaled: no frame shows both boundaries of the host lane", file=sys.stderr)
        else:
            print(f"host lane {result.lane_width_m:.2f} m wide with this camera (--lane-width {args.lane_width:g})")
    return 0


def run(args: argparse.Namespace) -> int:
    handlers = {"scene": _scene, "chessboard": _chessboard, "vanishing": _vanishing}
    return handlers[args.method](args)
