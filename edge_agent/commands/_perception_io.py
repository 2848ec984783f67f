"""Helpers of the perception commands (detect, process, calibrate, doctor): the detector's options,
images in and JSON out.

Camera files are read by :mod:`edge_agent.sources.camera_file`, shared with ``process``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from edge_agent.errors import SourceError

if TYPE_CHECKING:
    from edge_agent.sources.perceived_video import DetectorNames, PerceptionSettings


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


def add_detector_arguments(parser: argparse._ActionsContainer) -> None:
    """The options of the lane detector, the same for ``detect`` and ``process``."""
    parser.add_argument("--model", type=Path, metavar="M.onnx", help="a CLRNet, UFLDv2 or LaneATT ONNX export")
    parser.add_argument("--card", type=Path, metavar="CARD", help="its model card (default: M.lane.yaml next to it)")
    parser.add_argument(
        "--threshold", type=float, default=0.75, help="minimum lane confidence 0..1 (default 0.75, as the thesis)"
    )
    parser.add_argument("--batch-size", type=int, default=1, help="images per model run (onnx)")
    parser.add_argument(
        "--roi-top", type=float, metavar="PX", help="ignore image rows above this one (sky; classical detector)"
    )
    parser.add_argument(
        "--roi-bottom", type=float, metavar="PX", help="ignore image rows below this one (bonnet; classical detector)"
    )
    parser.add_argument(
        "--mask",
        type=Path,
        metavar="MASK.png",
        help="an image the size of the frames, black where not to look (bonnet, timestamp; classical detector)",
    )


def check_detector_arguments(args: argparse.Namespace, onnx: bool) -> None:
    """ConfigError naming the option for a detector option out of range or not for this detector."""
    from edge_agent.sources.perceived_video import check_detector_choices

    check_detector_choices(
        args.threshold, args.batch_size, model=args.model is not None, onnx=onnx, card=args.card is not None,
        rows=args.roi_top is not None or args.roi_bottom is not None, mask=args.mask is not None,
        names=_option_names(),
    )  # fmt: skip


def _option_names() -> DetectorNames:
    """The detector's choices as the command line names them, in errors."""
    from edge_agent.sources.perceived_video import DetectorNames

    return DetectorNames(
        "--threshold", "--batch-size", "--model", "--card", "--roi-top/--roi-bottom", "--mask",
        "--refine-mounting", "--lane-width",
    )  # fmt: skip


def roi_options(args: argparse.Namespace) -> str:
    """The options that shape the classical detector's ROI, as the prefix of its errors."""
    return "--roi-top/--roi-bottom" + ("/--mask" if args.mask is not None else "")


def perception_settings(args: argparse.Namespace) -> PerceptionSettings:
    """``process``'s detector options as the :class:`PerceptionSettings` of a recorded drive."""
    from edge_agent.sources.perceived_video import PerceptionSettings, check_mounting_choices

    check_detector_arguments(args, onnx=args.model is not None)
    check_mounting_choices(args.refine_mounting, args.lane_width, _option_names())
    return PerceptionSettings(
        model=args.model, card=args.card, threshold=args.threshold, batch_size=args.batch_size,
        roi_top_px=args.roi_top, roi_bottom_px=args.roi_bottom, mask=args.mask,
        refine_mounting=args.refine_mounting, lane_width_m=args.lane_width,
    )  # fmt: skip
