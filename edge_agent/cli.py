"""``edge-agent``: the vehicle side (CONTRACT §1).

Each sub-command lives in ``edge_agent/commands/<name>.py`` with ``add_arguments(parser)`` and
``run(args) -> int``; command modules import their heavy dependencies inside ``run`` so that
``--help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from edge_agent.errors import EdgeError

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "simulate": ("edge_agent.commands.simulate", "write simulated recorded drives with known ground truth"),
    "process": ("edge_agent.commands.process", "process one recorded drive into upload bodies"),
    "decode": ("edge_agent.commands.decode", "print an upload body with plain [lon, lat, alt] polylines"),
    "detect": ("edge_agent.commands.detect", "lane detection only, on images"),
    "score": ("edge_agent.commands.score", "lane detections against TuSimple or CULane labels (accuracy, F1)"),
    "calibrate": ("edge_agent.commands.calibrate", "camera calibration from a road scene or chessboard photos"),
    "run": ("edge_agent.commands.run", "the vehicle daemon: process while idle, upload, pull tile deltas"),
    "status": ("edge_agent.commands.status", "what the daemon has queued, sent, failed and processing"),
    "doctor": ("edge_agent.commands.doctor", "library versions, ONNX providers and what was found"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="edge-agent", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module_name, help_text) in COMMANDS.items():
        module = importlib.import_module(module_name)
        cmd = sub.add_parser(name, help=help_text, description=help_text)
        module.add_arguments(cmd)
        cmd.set_defaults(_run=module.run)
    return parser


# FFmpeg and OpenCV print their own lines for a file they cannot read ("moov atom not found"), beside
# the one-line error the command gives; they are read when OpenCV loads, so set before any command
# imports it.  A user who wants them (debugging a codec) sets the variables; setdefault keeps theirs.
QUIET_NATIVE_LOGS = {"OPENCV_FFMPEG_LOGLEVEL": "-8", "OPENCV_LOG_LEVEL": "ERROR"}


def main(argv: Sequence[str] | None = None) -> int:
    for name, value in QUIET_NATIVE_LOGS.items():
        os.environ.setdefault(name, value)
    args = build_parser().parse_args(argv)
    try:
        return int(args._run(args))
    except EdgeError as exc:
        print(f"edge-agent {args.command}: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"edge-agent {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
