"""Crash safety of the vehicle's SQLite state: the writer process is killed with SIGKILL at random
moments of its writes, again and again, and after every kill the files must hold every committed
step exactly once (issue 9 item 1, third bullet).

Default run: 3 kills of each writer. The full run, 50 kills of each (``EDGE_CRASH_KILLS=N`` for more):

    EDGE_CRASH_FULL=1 .venv/bin/pytest -s tests/unit/edge/daemon/test_crash_outbox.py

``-s`` prints the counts.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from edge_agent.mapcache.store import TileCache, open_mapcache_db

from .helpers import read_state
from .mapcache_writer import TILE, expected_body

REPO = Path(__file__).resolve().parents[4]
FULL = os.environ.get("EDGE_CRASH_FULL") == "1"
KILLS = int(os.environ.get("EDGE_CRASH_KILLS", "50" if FULL else "3"))
PER_CHUNK = 3


def _spawn(module: str, *args: str) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen([sys.executable, "-m", module, *args], cwd=REPO, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip


def _run_and_kill(proc: subprocess.Popen[str], rng: random.Random, max_delay_s: float) -> tuple[bool, list[str]]:
    """Wait for "ready", let it write for a random moment, SIGKILL it; (killed?, its output lines)."""
    assert proc.stdout is not None
    first = proc.stdout.readline()
    assert first.startswith("ready"), first + (proc.stderr.read() if proc.stderr else "")
    time.sleep(rng.uniform(0.0, max_delay_s))
    killed = proc.poll() is None
    if killed:
        proc.send_signal(signal.SIGKILL)
    # Not communicate(): it reads the raw pipe and would skip what readline() has already buffered.
    with proc:  # closes the pipes and waits
        out = proc.stdout.read()
        err = proc.stderr.read() if proc.stderr else ""
    if not killed:
        assert proc.returncode == 0, err
    lines = out.splitlines()
    if killed and out and not out.endswith("\n"):
        # Killed in the middle of printing a line: that step was not reported (print() writes its
        # words one by one, so the kill can land between them: a CI run once read "put" with nothing after it).
        lines = lines[:-1]
    return killed, [first.strip(), *lines]


class OutboxModel:
    """What the writer has reported as committed, across all its runs."""

    def __init__(self) -> None:
        self.puts: dict[int, list[str]] = {}
        self.acks: set[str] = set()
        self.committed = 0  # the checkpoint found after the previous run
        self.run_start = 0
        self.run_last: int | None = None  # last chunk this run reported

    def feed(self, lines: list[str]) -> None:
        self.run_last = None
        for line in lines:
            word, *rest = line.split()
            if word == "ready":
                # The writer resumes exactly where the database said the last run stopped.
                self.run_start = int(rest[0])
                assert self.run_start == self.committed, (self.run_start, self.committed)
            elif word == "put":
                chunk = int(rest[0])
                assert chunk not in self.puts, f"chunk {chunk} queued twice"
                assert chunk == (self.run_start if self.run_last is None else self.run_last + 1)
                self.puts[chunk] = rest[1:]
                self.run_last = chunk
            elif word == "ack":
                self.acks.add(rest[0])

    def check(self, db: Path) -> int:
        state = read_state(db)
        assert state["integrity"] == "ok"
        rows = {key: (source, st) for key, source, st, _ in state["uploads"]}
        sources = [source for source, _ in rows.values()]
        assert len(sources) == len(set(sources)), "an upload was queued twice"
        _, checkpoint, _ = state["recordings"]["rec"]
        committed = 0 if checkpoint is None else checkpoint["next"]
        # Exactly the uploads of the committed chunks: nothing lost, nothing extra.
        assert set(sources) == {f"rec#{c}.{n}" for c in range(committed) for n in range(PER_CHUNK)}
        # Everything this run reported is committed; at most one more (killed before it could print).
        reported = self.run_start if self.run_last is None else self.run_last + 1
        assert committed in (reported, reported + 1), (committed, reported)
        for chunk, keys in self.puts.items():
            assert [rows[k][0] for k in keys] == [f"rec#{chunk}.{n}" for n in range(PER_CHUNK)]
        for key in self.acks:
            assert rows[key][1] == "sent", f"acknowledged upload {key} is {rows[key][1]}"
        self.committed = committed
        return committed


def _outbox_crash_loop(tmp_path: Path, kills: int, seed: int) -> dict[str, int]:
    db = tmp_path / "state.sqlite"
    rng = random.Random(seed)
    endless = str(10**9)  # the killed runs never run out of work
    model = OutboxModel()
    landed = runs = 0
    while landed < kills:
        proc = _spawn("tests.unit.edge.daemon.outbox_writer", str(db), "--chunks", endless,
                      "--per-chunk", str(PER_CHUNK), "--seed", str(runs))  # fmt: skip
        killed, lines = _run_and_kill(proc, rng, max_delay_s=0.25)
        assert killed, "the writer finished before it was killed"
        runs += 1
        landed += 1
        model.feed(lines)
        model.check(db)
    # A last run without a kill finishes the work (20 chunks more): every upload queued once, acknowledged.
    chunks = model.check(db) + 20
    proc = _spawn("tests.unit.edge.daemon.outbox_writer", str(db), "--chunks", str(chunks),
                  "--per-chunk", str(PER_CHUNK), "--seed", "999")  # fmt: skip
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    model.feed(out.splitlines())
    assert model.check(db) == chunks
    state = read_state(db)
    assert len(state["uploads"]) == chunks * PER_CHUNK
    assert all(st == "sent" for _, _, st, _ in state["uploads"])
    assert state["recordings"]["rec"][0] == "done"
    return {"kills": landed, "runs": runs + 1, "chunks_before_last_run": len(model.puts)}


def test_outbox_writer_killed_a_few_times(tmp_path):
    result = _outbox_crash_loop(tmp_path, 3, seed=1)
    assert result["kills"] == 3, result
    print(f"outbox crash test (reduced): {result}")


@pytest.mark.slow
@pytest.mark.skipif(not FULL, reason="the full crash run: EDGE_CRASH_FULL=1")
def test_outbox_writer_killed_at_least_50_times(tmp_path):
    result = _outbox_crash_loop(tmp_path, max(KILLS, 50), seed=2)
    assert result["kills"] >= 50, result
    print(f"outbox crash test (full): {result}")


def _mapcache_crash_loop(tmp_path: Path, kills: int, seed: int) -> int:
    db = tmp_path / "mapcache.sqlite"
    rng = random.Random(seed)
    reported = 0
    for _ in range(kills):
        proc = _spawn("tests.unit.edge.daemon.mapcache_writer", str(db))
        killed, lines = _run_and_kill(proc, rng, max_delay_s=0.4)
        assert killed
        applied = [int(line.split()[1]) for line in lines if line.startswith("applied")]
        reported = max([reported, *applied])
        conn = open_mapcache_db(db)
        try:
            assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
            cache = TileCache(conn)
            version = cache.version(TILE)
            assert version is not None and version in (reported, reported + 1)
            # The tile is one whole version, byte for byte, never a mix of two.
            assert cache.body(TILE) == expected_body(version)
        finally:
            conn.close()
    return reported


def test_mapcache_apply_killed_leaves_a_whole_version(tmp_path):
    versions = _mapcache_crash_loop(tmp_path, 3, seed=3)
    assert versions >= 1
    print(f"map cache crash test (reduced): 3 kills, {versions} versions applied")


@pytest.mark.slow
@pytest.mark.skipif(not FULL, reason="the full crash run: EDGE_CRASH_FULL=1")
def test_mapcache_apply_killed_at_least_50_times(tmp_path):
    kills = max(KILLS, 50)
    versions = _mapcache_crash_loop(tmp_path, kills, seed=4)
    assert versions >= kills // 2
    print(f"map cache crash test (full): {kills} kills, {versions} versions applied")
