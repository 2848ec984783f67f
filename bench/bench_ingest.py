"""Sustained upload ingestion through the real server and PostGIS, beside a bare validated echo.

    scripts/with-db.sh .venv/bin/python -m bench.bench_ingest [--seconds 20] [--connections 64] [--workers 1]
        [--cache-tokens]

Both servers run the same way (uvicorn, uvloop, httptools, one process unless --workers) and get
the same load from wrk on loopback: a realistic upload, a 1 km drive (two boundaries and the
trajectory, 5 m vertex spacing, delta-varint-e7), from 1000 vehicles, each request with a new
Idempotency-Key. The echo parses and validates the body with the same schema and answers 201 without
touching the database, so the ratio is the cost of authentication, the rules, and durable storage.
CPU seconds per upload of each process say where the time goes.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import uuid
from datetime import UTC, datetime, timedelta
from pathlib import Path

import httpx
import numpy as np
import psycopg

from bench.common import free_port, libpq, scratch_database, start, start_api, tmpdir, wrk
from edge_agent.codec.polyline import encode

OPERATOR = "bench-operator-token-0123456789"
N_VEHICLES = 1000


def drive_body(vehicle_id: str, rng: np.random.Generator) -> dict:
    t0 = datetime.now(UTC).replace(microsecond=0) - timedelta(hours=2)
    s = np.arange(0.0, 1000.0 + 1e-9, 5.0)
    heading = 0.3 + 0.0004 * s  # a gentle curve, R = 2.5 km
    east = np.cumsum(np.cos(heading)) * 5.0
    north = np.cumsum(np.sin(heading)) * 5.0
    lat0, lon0 = 40.235 + rng.uniform(-0.2, 0.2), -76.94 + rng.uniform(-0.2, 0.2)

    def poly(offset: float) -> dict:
        e = east - offset * np.sin(heading) + rng.normal(0, 0.02, len(s))
        n = north + offset * np.cos(heading) + rng.normal(0, 0.02, len(s))
        lon = lon0 + e / (111_320.0 * np.cos(np.radians(lat0)))
        lat = lat0 + n / 110_540.0
        return {"encoding": "delta-varint-e7", "data": encode(np.column_stack([lon, lat, np.full(len(s), 120.0)]))}

    return {
        "schema": "lane-upload/1",
        "vehicle_id": vehicle_id,
        "drive_id": f"d-{rng.integers(1 << 60):x}",
        "started_at": t0.isoformat().replace("+00:00", "Z"),
        "ended_at": (t0 + timedelta(seconds=37)).isoformat().replace("+00:00", "Z"),
        "lanes": [
            {
                "time_stamp": int(t0.timestamp() * 1000),
                "road_id": f"osm:way/{rng.integers(1, 400)}",
                "lane_id": 2,
                "lane_count": 3,
                "confidence": 0.9,
                "left_boundary": poly(1.825),
                "right_boundary": poly(-1.825),
                "trajectory": poly(0.0),
                "left_type": "dashed",
                "right_type": "dashed",
            }
        ],
    }


def lua_script(path: Path, pairs: list[tuple[str, str]]) -> Path:
    """wrk script: round-robin over vehicles, a fresh Idempotency-Key per request.

    The key prefix is new for every script written (Lua's unseeded math.random would repeat keys
    between runs, and repeated keys are answered from storage, which is cheaper than a new upload).
    """
    rows = ",\n".join(f"{{{json.dumps(t)}, {json.dumps(b)}}}" for t, b in pairs)
    path.write_text(
        f"local items = {{\n{rows}\n}}\n"
        "local n = 0\n"
        f"local prefix = '{uuid.uuid4().hex}'\n"
        "request = function()\n"
        "  n = n + 1\n"
        "  local item = items[(n % #items) + 1]\n"
        "  local headers = {['Content-Type'] = 'application/json', ['Authorization'] = 'Bearer ' .. item[1],\n"
        "                   ['Idempotency-Key'] = prefix .. '-' .. n}\n"
        "  return wrk.format('POST', '/v1/uploads', headers, item[2])\n"
        "end\n"
    )
    return path


def cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def tree_cpu_s(pid: int) -> float:
    """CPU of a process and its children (uvicorn --workers forks)."""
    total = cpu_s(pid)
    for child in Path("/proc").glob("[0-9]*"):
        try:
            if int(child.joinpath("stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                total += cpu_s(int(child.name))
        except (OSError, ValueError):
            pass
    return total


def postgres_cpu_s() -> float:
    total = 0.0
    for proc in Path("/proc").glob("[0-9]*"):
        try:
            if proc.joinpath("comm").read_text().strip() == "postgres":
                total += cpu_s(int(proc.name))
        except (OSError, ValueError):
            pass
    return total


def measure(
    name: str, base_url: str, pid: int, pairs: list[tuple[str, str]], tmp: Path, args: argparse.Namespace
) -> dict:
    # warm-up (pools, prepared statements), then the measured run, each with keys never used before
    wrk(base_url, lua_script(tmp / "warmup.lua", pairs), seconds=3, connections=args.connections)
    script = lua_script(tmp / "uploads.lua", pairs)
    api0, pg0 = tree_cpu_s(pid), postgres_cpu_s()
    res = wrk(base_url, script, seconds=args.seconds, connections=args.connections)
    api1, pg1 = tree_cpu_s(pid), postgres_cpu_s()
    n = max(res.requests, 1)
    return {
        "name": name,
        "rps": res.requests_per_s,
        "p50": res.p50_ms,
        "p99": res.p99_ms,
        "non2xx": res.non_2xx,
        "errors": res.errors,
        "api_ms": (api1 - api0) / n * 1e3,
        "pg_ms": (pg1 - pg0) / n * 1e3,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=int, default=20)
    ap.add_argument("--connections", type=int, default=64)
    ap.add_argument("--workers", type=int, default=1, help="uvicorn processes of the real API")
    ap.add_argument(
        "--cache-tokens",
        action="store_true",
        help="CLOUD_CACHE_TOKENS=true: no token query per upload (docs/scaling.md)",
    )
    args = ap.parse_args()
    tmp = tmpdir()
    rng = np.random.default_rng(7)
    with scratch_database("bench_ingest") as db_url:
        env = {**os.environ, "CLOUD_DATABASE_URL": db_url, "CLOUD_OPERATOR_TOKEN": OPERATOR, "CLOUD_DB_POOL_MAX": "32"}
        if args.cache_tokens:
            env["CLOUD_CACHE_TOKENS"] = "true"
        port, echo_port = free_port(), free_port()
        api = start_api(env, port, tmp / "api.log", args.workers)
        echo = start(
            [
                sys.executable,
                "-m",
                "uvicorn",
                "bench.echo_app:app",
                "--port",
                str(echo_port),
                "--loop",
                "uvloop",
                "--http",
                "httptools",
                "--no-access-log",
                "--log-level",
                "warning",
            ],
            env,
            f"http://127.0.0.1:{echo_port}/healthz",
            tmp / "echo.log",
        )
        try:
            pairs = []
            with httpx.Client(base_url=api.url, headers={"Authorization": f"Bearer {OPERATOR}"}) as op:
                for k in range(N_VEHICLES):
                    token = op.post("/v1/vehicles", json={"vehicle_id": f"bench-{k}"}).json()["token"]
                    pairs.append((token, json.dumps(drive_body(f"bench-{k}", rng))))
            size = np.mean([len(b) for _, b in pairs])
            results = [
                measure("bare FastAPI validated echo", echo.url, echo.proc.pid, pairs, tmp, args),
                measure("hdmap API + PostGIS", api.url, api.proc.pid, pairs, tmp, args),
            ]
            with psycopg.connect(libpq(db_url)) as conn:
                stored = conn.execute("SELECT count(*), (SELECT count(*) FROM observations) FROM uploads").fetchone()
        finally:
            api.stop()
            echo.stop()
    print(
        f"\ningest benchmark: {args.seconds} s per server, {args.connections} connections, {N_VEHICLES} vehicles, "
        f"upload {size / 1024:.1f} KiB (1 km: 2 boundaries + trajectory), api workers={args.workers}, "
        f"token cache {'on' if args.cache_tokens else 'off'}, "
        f"{os.cpu_count()} cores shared by wrk, the server and PostgreSQL\n"
    )
    header = f"{'server':32} {'uploads/s':>10} {'p50 ms':>8} {'p99 ms':>8} {'non-2xx':>8}"
    print(f"{header} {'api cpu ms/up':>14} {'pg cpu ms/up':>13}")
    for r in results:
        print(
            f"{r['name']:32} {r['rps']:10.0f} {r['p50']:8.1f} {r['p99']:8.1f} {r['non2xx'] + r['errors']:8d} "
            f"{r['api_ms']:14.2f} {r['pg_ms']:13.2f}"
        )
    print(
        f"\nratio real/echo: {results[1]['rps'] / results[0]['rps']:.2f}   target: >= 700 uploads/s with p99 < 100 ms"
    )
    print(f"stored: {stored[0]} uploads, {stored[1]} observations")
    time.sleep(0)


if __name__ == "__main__":
    main()
