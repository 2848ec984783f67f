"""``edge-agent decode FILE``: an upload body with every polyline as plain ``[lon, lat, alt]`` arrays.

Accepts the JSON or the KML form (either may be gzipped); prints JSON to stdout.
"""

from __future__ import annotations

import argparse
import gzip
import json
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", type=Path, metavar="FILE", help="an upload body (JSON or KML, optionally gzipped)")
    parser.add_argument("--compact", action="store_true", help="one line instead of indented JSON")


def run(args: argparse.Namespace) -> int:
    from pydantic import ValidationError

    from edge_agent.codec.polyline import PolylineDecodeError
    from edge_agent.errors import SourceError, os_reason
    from edge_agent.uplink.kml import from_kml, plain_coordinates
    from edge_agent.uplink.wire import LaneUpload

    path: Path = args.file
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise SourceError(f"{path}: {os_reason(exc)}") from None
    if raw[:2] == b"\x1f\x8b":
        try:
            raw = gzip.decompress(raw)
        except (OSError, EOFError) as exc:
            raise SourceError(f"{path}: bad gzip data: {exc}") from None
    if raw.lstrip()[:1] == b"<":
        upload = from_kml(raw, str(path))
    else:
        try:
            upload = LaneUpload.model_validate_json(raw)
        except ValidationError as exc:
            first = exc.errors()[0]
            where = ".".join(str(p) for p in first["loc"])
            raise SourceError(f"{path}: not a lane-upload/1 body: {where}: {first['msg']}") from None
    body = json.loads(upload.to_json_bytes())
    for i, lane in enumerate(upload.lanes):
        for name in ("left_boundary", "right_boundary", "trajectory"):
            line = getattr(lane, name)
            if line is None:
                continue
            try:
                coords = plain_coordinates(line)
            except PolylineDecodeError as exc:
                raise SourceError(f"{path}: lanes[{i}].{name}: {exc}") from None
            body["lanes"][i][name] = {"coordinates": [list(c) for c in coords]}
    print(json.dumps(body, indent=None if args.compact else 2))
    return 0
