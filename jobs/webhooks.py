"""Webhook targets, signatures and one delivery attempt (no Celery here).

A delivery is ``POST <callback_url>`` with the job JSON as body and headers

* ``X-To2cad-Timestamp``: Unix seconds when the attempt was signed;
* ``X-To2cad-Signature``: ``sha256=<hex HMAC-SHA256(secret, timestamp + "." + body)>``;
* ``X-To2cad-Event``: ``job.succeeded`` | ``job.failed`` | ``job.cancelled``;
* ``X-To2cad-Delivery``: ``<job id>.<attempt>``.

Targets must be ``http(s)`` URLs whose host resolves only to public addresses,
unless ``TO2CAD_WEBHOOK_ALLOW_PRIVATE`` is set; the check runs at submission
and again before every attempt (a name may resolve differently later).
"""

from __future__ import annotations

import hashlib
import hmac
import ipaddress
import socket
import time
from dataclasses import dataclass
from urllib.parse import urlsplit

import httpx

MAX_URL_LENGTH = 2048
SIGNATURE_HEADER = "X-To2cad-Signature"
TIMESTAMP_HEADER = "X-To2cad-Timestamp"


class InvalidCallback(ValueError):
    """A ``callback_url`` the service refuses to call."""


def _addresses(host: str) -> list[ipaddress.IPv4Address | ipaddress.IPv6Address]:
    try:
        return [ipaddress.ip_address(host.strip("[]"))]
    except ValueError:
        pass
    try:
        infos = socket.getaddrinfo(host, None, proto=socket.IPPROTO_TCP)
    except (socket.gaierror, UnicodeError) as exc:
        raise InvalidCallback(f"callback host {host!r} does not resolve") from exc
    return [ipaddress.ip_address(str(info[4][0]).split("%", 1)[0]) for info in infos]


def _is_public(address: ipaddress.IPv4Address | ipaddress.IPv6Address) -> bool:
    if isinstance(address, ipaddress.IPv6Address) and address.ipv4_mapped is not None:
        address = address.ipv4_mapped
    return not (address.is_private or address.is_loopback or address.is_link_local
                or address.is_multicast or address.is_reserved or address.is_unspecified)


def check_callback_url(url: str, *, allow_private: bool) -> str:
    """Return ``url`` if the service may POST to it, else raise :class:`InvalidCallback`."""
    url = url.strip()
    if not url or len(url) > MAX_URL_LENGTH:
        raise InvalidCallback("callback_url must be 1 to 2048 characters")
    if any(ord(ch) < 0x21 or ord(ch) == 0x7F for ch in url):
        raise InvalidCallback("callback_url must not contain spaces or control characters")
    try:
        parts = urlsplit(url)
        port = parts.port
    except ValueError as exc:
        raise InvalidCallback(f"callback_url is not a valid URL: {exc}") from exc
    if parts.scheme not in ("http", "https") or not parts.hostname:
        raise InvalidCallback("callback_url must be an http:// or https:// URL with a host")
    if parts.username or parts.password:
        raise InvalidCallback("callback_url must not carry credentials")
    del port
    if not allow_private:
        blocked = [str(a) for a in _addresses(parts.hostname) if not _is_public(a)]
        if blocked:
            raise InvalidCallback(f"callback_url resolves to a private or loopback address "
                                  f"({', '.join(blocked)})")
    return url


def sign(secret: str, timestamp: int, body: bytes) -> str:
    """``sha256=<hex>`` of HMAC-SHA256 over ``b"<timestamp>." + body``."""
    mac = hmac.new(secret.encode("utf-8"), f"{timestamp}.".encode() + body, hashlib.sha256)
    return f"sha256={mac.hexdigest()}"


def verify(secret: str, timestamp: str, body: bytes, signature: str, *,
           tolerance_s: float = 300.0, now: float | None = None) -> bool:
    """The receiver's check (as in the README): signature matches and is recent."""
    try:
        ts = int(timestamp)
    except ValueError:
        return False
    if abs((time.time() if now is None else now) - ts) > tolerance_s:
        return False
    return hmac.compare_digest(sign(secret, ts, body), signature)


@dataclass(frozen=True)
class Attempt:
    status_code: int | None
    error: str | None
    seconds: float

    @property
    def ok(self) -> bool:
        return self.status_code is not None and 200 <= self.status_code < 300


def deliver(url: str, body: bytes, *, secret: str, event: str, delivery_id: str,
            timeout_s: float) -> Attempt:
    """One POST; never raises for network trouble (the result says what happened)."""
    timestamp = int(time.time())
    headers = {
        "Content-Type": "application/json", "User-Agent": "to2cad-webhook/1",
        TIMESTAMP_HEADER: str(timestamp), SIGNATURE_HEADER: sign(secret, timestamp, body),
        "X-To2cad-Event": event, "X-To2cad-Delivery": delivery_id,
    }
    t0 = time.monotonic()
    try:
        response = httpx.post(url, content=body, headers=headers, timeout=timeout_s,
                              follow_redirects=False)
    except httpx.HTTPError as exc:
        return Attempt(None, f"{type(exc).__name__}: {exc}"[:500], time.monotonic() - t0)
    error = None if 200 <= response.status_code < 300 else f"HTTP {response.status_code}"
    return Attempt(response.status_code, error, time.monotonic() - t0)
