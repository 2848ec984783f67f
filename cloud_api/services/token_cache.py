"""Which vehicle a token belongs to, remembered in-process so that a request needs no database round trip.

Forgotten entirely on any change to ``vehicles`` (a revocation), told by the change listener
(cloud_api/db/listener.py), and used only while that listener is live: a revoked token is refused
by every API process as soon as the notification arrives (never more than the listener's STALE_AFTER_S,
1.5 s, after the commit). The revoking process forgets at once. Only known tokens are remembered: an unknown
one is looked up every time, so a stream of bad tokens cannot fill the cache.

Off unless ``CLOUD_CACHE_TOKENS`` is set: by default every request authenticates against the
database, so that a revocation is immediate on every replica (docs/scaling.md §2).

Always on, whatever the setting, are *hints*: which vehicle a token that once authenticated belongs
to.  A token never changes hands (a vehicle id is never registered twice, and a revocation is final),
so the hint is only ever wrong about whether the token is still live, and a hint is never trusted on
its own: the upload route checks it inside the statement that stores the upload (``token_live`` in
db/queries.py), which saves the separate token query and keeps a revocation immediate.
"""

from __future__ import annotations

from cloud_api.db.listener import Liveness
from cloud_api.services.lru import BoundedLru

MAX_TOKENS = 10_000


class TokenCache:
    def __init__(self, listener: Liveness, enabled: bool) -> None:
        self.listener = listener
        self.enabled = enabled
        self.vehicles: BoundedLru[bytes, str] = BoundedLru(MAX_TOKENS, lambda _: 1)
        self.hints: BoundedLru[bytes, str] = BoundedLru(MAX_TOKENS, lambda _: 1)

    def get(self, token_hash: bytes) -> str | None:
        return self.vehicles.get(token_hash) if self.enabled and self.listener.live else None

    def generation(self) -> int:
        return self.listener.generation

    def put(self, generation: int, token_hash: bytes, vehicle_id: str) -> None:
        if self.enabled and self.listener.live and self.listener.generation == generation:
            self.vehicles.put(token_hash, vehicle_id)

    def forget(self, _payload: str = "*") -> None:
        self.vehicles.clear()

    def hint(self, token_hash: bytes) -> str | None:
        """The vehicle a token belonged to when it last authenticated; whether it is live is unknown."""
        return self.hints.get(token_hash)

    def remember(self, token_hash: bytes, vehicle_id: str) -> None:
        """A token the database just confirmed (only known tokens: bad ones cannot fill the hints)."""
        self.hints.put(token_hash, vehicle_id)

    def drop_hint(self, token_hash: bytes) -> None:
        self.hints.pop(token_hash)
