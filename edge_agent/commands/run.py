"""`edge-agent run --config FILE`: the vehicle daemon (docs/vehicle-daemon.md)."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", type=Path, required=True, metavar="FILE", help="the daemon's YAML configuration")
    parser.add_argument(
        "--check", action="store_true", help="validate the configuration and the processing setup, then exit"
    )


def configure_logging(level: str) -> None:
    logging.basicConfig(
        level=getattr(logging, level.upper()),
        stream=sys.stderr,
        format="%(asctime)s %(levelname)s %(threadName)s %(name)s: %(message)s",
    )


def run(args: argparse.Namespace) -> int:
    from edge_agent.daemon.config import load_config
    from edge_agent.daemon.preflight import check_state_dir
    from edge_agent.daemon.processor import PipelineProcessor
    from edge_agent.daemon.runner import Daemon

    config = load_config(args.config)
    processor = PipelineProcessor(config)
    if args.check:
        check_state_dir(config)
        print(f"{args.config}: configuration valid")
        return 0
    configure_logging(config.log_level)
    daemon = Daemon(config, processor)
    daemon.install_signal_handlers()
    return daemon.run()
