"""What ``edge-agent run --check`` verifies beyond the configuration's own validation.

The configuration can be valid and the daemon still unable to start: a ``state_dir`` that is a file
or lies under one, a folder it may not write, or a state database that is not one.  These fail at
start-up anyway, but ``--check`` is what an installer runs before enabling the service, so it looks
without creating or changing anything.
"""

from __future__ import annotations

import os
import sqlite3
from pathlib import Path

from edge_agent.daemon.config import DaemonConfig
from edge_agent.errors import ConfigError
from edge_agent.output import check_folder


def check_state_dir(config: DaemonConfig) -> None:
    """An error naming ``state_dir`` when the daemon could not keep its state there."""
    path = config.state_dir
    check_folder(path, "state_dir")  # a file, or a path under one (OutputError)
    nearest = next(p for p in (path, *path.parents) if p.exists())
    if not os.access(nearest, os.W_OK | os.X_OK):
        raise ConfigError(f"state_dir {path}: {nearest} is not writable by this user")
    for db in (config.state_db, config.mapcache_db):
        if db.exists():
            _check_database(db)


def _check_database(db: Path) -> None:
    try:
        conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    except sqlite3.Error as exc:
        raise ConfigError(f"{db}: cannot be opened: {exc}") from None
    try:
        conn.execute("PRAGMA schema_version").fetchone()  # reads the header: fails on a file that is not SQLite
    except sqlite3.Error as exc:
        raise ConfigError(f"{db}: not a usable state database: {exc}") from None
    finally:
        conn.close()
