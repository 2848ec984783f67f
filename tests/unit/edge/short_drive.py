"""A short simulated drive for end-to-end tests: ``edge-agent simulate`` run as its own process."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[3]


def simulate_short_drive(out: Path, max_frames: int, scale: float = 0.25) -> Path:
    """One drive of the built-in scenario (seed 3), its first ``max_frames`` frames, into ``out``."""
    cmd = [sys.executable, "-m", "edge_agent", "simulate", "--drives", "1", "--seed", "3", "--scale", str(scale),
           "--max-frames", str(max_frames), "--quiet", "--out", str(out)]  # fmt: skip
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return out
