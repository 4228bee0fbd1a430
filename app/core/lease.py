"""One live process owns a session: a lease in the database (owner + heartbeat), not a lock file.

A lock file beside the database would stay behind when the database is copied, and not
travel with it to a network share; the lease lives in the ``sessions`` row itself. The
owner is ``host:pid:token`` (the token tells two stores of one process apart, and a reused
pid from a stale one); every store refreshes ``heartbeat_unix`` of the sessions it holds
every ``HEARTBEAT_S`` (its flusher thread does it). Resuming a session whose owner is alive
is refused with a message naming the owner; an owner is dead, and its session can be taken
over, when its heartbeat is older than ``LEASE_TTL_S``, or when it runs on this host and
its process is gone (or, in this process, its store was closed or abandoned).
"""

from __future__ import annotations

import os
import socket
import time
import uuid
import weakref
from datetime import UTC, datetime
from typing import Any

from app.core.processes import pid_alive

HEARTBEAT_S = 2.0
"""Seconds between heartbeats of a live owner."""
LEASE_TTL_S = 20.0
"""A heartbeat older than this means the owner is gone (hung, killed, or its machine is off)."""

HOST = socket.gethostname()
_LIVE_TOKENS: weakref.WeakValueDictionary[str, Any] = weakref.WeakValueDictionary()
"""Owner ids of this process's open stores (a store closed, or crashed in a test, is not here)."""


def new_owner(store: Any) -> str:
    owner = f"{HOST}:{os.getpid()}:{uuid.uuid4().hex[:12]}"
    _LIVE_TOKENS[owner] = store
    return owner


def forget_owner(owner: str) -> None:
    _LIVE_TOKENS.pop(owner, None)


def owner_alive(row: dict[str, Any], now: float | None = None) -> bool:
    """Is the lease of this sessions row held by a live process?"""
    owner = row.get("owner")
    if not owner:
        return False
    now = time.time() if now is None else now
    if row.get("heartbeat_unix") is None or now - float(row["heartbeat_unix"]) > LEASE_TTL_S:
        return False
    if row.get("owner_host") != HOST:
        return True  # another machine, fresh heartbeat: trust it
    pid = int(row.get("owner_pid") or 0)
    if pid == os.getpid():
        store = _LIVE_TOKENS.get(owner)
        return store is not None and not getattr(store, "_closed", True)
    return pid > 0 and pid_alive(pid)


def describe(row: dict[str, Any], now: float | None = None) -> str:
    """'pid 1234 on host lab-3 since 2026-01-05 10:12 UTC (last heartbeat 1 s ago)'."""
    now = time.time() if now is None else now
    since = str(row.get("owner_since_utc") or "?")
    try:
        since = datetime.fromisoformat(since).astimezone(UTC).strftime("%Y-%m-%d %H:%M:%S UTC")
    except ValueError:
        pass
    beat = row.get("heartbeat_unix")
    ago = f"{max(0.0, now - float(beat)):.0f} s ago" if beat is not None else "never"
    return f"pid {row.get('owner_pid')} on host {row.get('owner_host')} since {since} (last heartbeat {ago})"
