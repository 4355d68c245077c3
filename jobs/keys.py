"""API keys of tenants: created once, shown once, stored only as a SHA-256 hash.

A key reads ``t2c_<id>_<secret>``: ``id`` (public, 12 hex digits) names the key
in ``to2cad keys list|revoke`` and in logs; ``secret`` (32 random bytes,
url-safe) makes it unguessable. Because the secret has 256 bits of entropy a
plain SHA-256 is a safe verifier (no slow password hash needed), and lookups
by hash are one indexed query.
"""

from __future__ import annotations

import hashlib
import re
import secrets
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

from sqlalchemy import Connection, Engine, bindparam, select, update
from sqlalchemy.orm import sessionmaker

from jobs.db import connected
from jobs.models import ApiKey, utcnow

KEY_PREFIX = "t2c_"
_TENANT = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


class InvalidTenant(ValueError):
    pass


#: shortest per-key webhook secret (as TO2CAD_WEBHOOK_SECRET)
MIN_WEBHOOK_SECRET = 16


class InvalidWebhookSecret(ValueError):
    pass


@dataclass(frozen=True)
class KeyView:
    id: str
    tenant: str
    callback_url: str | None
    created_at: datetime
    revoked_at: datetime | None
    #: the key's own webhook secret (None: the service-wide one); never shown
    webhook_secret: str | None = field(default=None, repr=False)

    @property
    def is_revoked(self) -> bool:
        return self.revoked_at is not None


def hash_key(key: str) -> str:
    return hashlib.sha256(key.encode("utf-8")).hexdigest()


def _view(row: Any) -> KeyView:
    """The view of an ``ApiKey`` (ORM object or Core row: the same attribute names)."""
    return KeyView(row.id, row.tenant, row.callback_url, row.created_at, row.revoked_at,
                   row.webhook_secret)


#: the most key records an API process keeps in its lookup cache
KEY_CACHE_ENTRIES = 1024


class KeyStore:
    """API keys over the ledger's engine.

    ``cache_s`` > 0: :meth:`lookup` keeps the records of known keys (revoked or not) for
    that many seconds per process, so that a status poll costs no key query; a
    revocation then holds on every process within ``cache_s``. Unknown keys are never
    cached (a key created a moment ago works at once; random keys cannot fill it).
    """

    def __init__(self, engine: Engine, *, cache_s: float = 0.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.engine = engine
        self._sessions = sessionmaker(engine, expire_on_commit=False)
        #: keys are revoked, never deleted: once one exists, every later answer is True
        self._some_exist = False
        self._cache_s = cache_s
        self._clock = clock
        self._cache: OrderedDict[str, tuple[float, KeyView]] = OrderedDict()
        self._cache_lock = threading.Lock()

    def create(self, tenant: str, *, callback_url: str | None = None,
               webhook_secret: str | None = None) -> tuple[KeyView, str]:
        """A new key of ``tenant``: its record and the key itself (never stored).

        ``webhook_secret``: the HMAC key of its jobs' webhooks (default: the service's)."""
        if not _TENANT.fullmatch(tenant):
            raise InvalidTenant(f"invalid tenant name {tenant!r} (letters, digits, _ . -)")
        if webhook_secret is not None and (len(webhook_secret) < MIN_WEBHOOK_SECRET
                                           or not webhook_secret.isprintable()):
            raise InvalidWebhookSecret(f"a webhook secret needs at least {MIN_WEBHOOK_SECRET} "
                                       "printable characters")
        key_id = secrets.token_hex(6)
        key = f"{KEY_PREFIX}{key_id}_{secrets.token_urlsafe(32)}"
        row = ApiKey(id=key_id, tenant=tenant, key_hash=hash_key(key), callback_url=callback_url,
                     created_at=utcnow(), revoked_at=None, webhook_secret=webhook_secret)
        with self._sessions() as session, session.begin():
            session.add(row)
        return _view(row), key

    def list(self, *, tenant: str | None = None) -> list[KeyView]:
        with self._sessions() as session:
            query = select(ApiKey).order_by(ApiKey.tenant, ApiKey.created_at)
            if tenant is not None:
                query = query.where(ApiKey.tenant == tenant)
            return [_view(row) for row in session.scalars(query)]

    def revoke(self, key_id: str) -> bool:
        """Revoke the key (idempotent); False if no such key."""
        with self._sessions() as session, session.begin():
            row = session.get(ApiKey, key_id)
            if row is None:
                return False
            if row.revoked_at is None:
                session.execute(update(ApiKey).where(ApiKey.id == key_id)
                                .values(revoked_at=utcnow()))
            return True

    def lookup(self, key: str, *, connection: Connection | None = None) -> KeyView | None:
        """The record of ``key`` (revoked or not), or None for an unknown key: one Core
        query, or none while the cache holds the key (see the class)."""
        digest = hash_key(key)
        now = self._clock()
        if self._cache_s > 0:
            with self._cache_lock:
                hit = self._cache.get(digest)
                if hit is not None and hit[0] > now:
                    return hit[1]
        with connected(self.engine, connection) as conn:
            row = conn.execute(_BY_HASH, {"h": digest}).first()
        if row is None:
            return None
        view = _view(row)
        if self._cache_s > 0:
            with self._cache_lock:
                self._cache[digest] = (now + self._cache_s, view)
                self._cache.move_to_end(digest)
                while len(self._cache) > KEY_CACHE_ENTRIES:
                    self._cache.popitem(last=False)
        return view

    def webhook_secret(self, key_id: str) -> str | None:
        """The key's own webhook secret, or None (no such key, or none of its own)."""
        with self.engine.connect() as connection:
            return connection.execute(_SECRET_OF, {"id": key_id}).scalar()

    def any_exist(self, *, connection: Connection | None = None) -> bool:
        if not self._some_exist:
            with connected(self.engine, connection) as conn:
                self._some_exist = conn.execute(_ANY_KEY).first() is not None
        return self._some_exist


_KEYS = ApiKey.__table__
_BY_HASH = select(_KEYS).where(_KEYS.c.key_hash == bindparam("h"))
_ANY_KEY = select(_KEYS.c.id).limit(1)
_SECRET_OF = select(_KEYS.c.webhook_secret).where(_KEYS.c.id == bindparam("id"))
