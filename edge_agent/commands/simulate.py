"""``edge-agent simulate``: recorded drives with known ground truth (CONTRACT §1, §4; docs/simulator.md)."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _scale(text: str) -> float:
    value = float(text)
    if not 0.1 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be in 0.1..1.0, got {value}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", type=Path, help="scenario YAML (default: the built-in thesis-like one)")
    parser.add_argument("--drives", type=_positive, help="number of drives (overrides the scenario)")
    parser.add_argument("--seed", type=int, help="random seed (overrides the scenario)")
    parser.add_argument(
        "--uploads-only", action="store_true", help="skip rendering; write upload bodies to DIR/uploads"
    )
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    parser.add_argument(
        "--workers", type=_positive, default=1, help="render drives in N parallel processes (default 1)"
    )
    parser.add_argument(
        "--scale", type=_scale, help="render at this fraction of the scenario's camera resolution (camera.scale)"
    )
    parser.add_argument("--max-frames", type=_positive, help="render at most N frames per drive (quick looks)")
    parser.add_argument("--quiet", action="store_true", help="print only the final summary")


def run(args: argparse.Namespace) -> int:
    from edge_agent.errors import ConfigError
    from edge_agent.output import check_folder
    from edge_agent.sim.runner import simulate
    from edge_agent.sim.scenario import load_scenario, validate_scenario

    scenario = load_scenario(args.scenario).with_overrides(drives=args.drives, seed=args.seed)
    if args.scale is not None:
        data = scenario.model_dump(by_alias=True)
        data["camera"]["scale"] = args.scale
        scenario = validate_scenario(data, "--scale")
    if args.workers > (os.cpu_count() or 1) * 4:
        raise ConfigError(f"--workers {args.workers} is far more than the {os.cpu_count()} cores here")
    check_folder(args.out)
    start = time.perf_counter()

    def report(msg: str) -> None:
        if not args.quiet:
            print(msg, flush=True)

    fleet = simulate(scenario, args.out, args.uploads_only, args.workers, args.max_frames, report)
    oracle = (args.out / "oracle.json").read_text()
    import json

    limit = json.loads(oracle)["limit_rmse_m"]
    what = "upload sets" if args.uploads_only else "drives"
    print(
        f"simulated {len(fleet.drives)} {what} of scenario {scenario.name!r} (seed {scenario.seed}) into {args.out} "
        f"in {time.perf_counter() - start:.1f} s; oracle limit_rmse_m = {limit}",
        file=sys.stdout,
    )
    return 0
