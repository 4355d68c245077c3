"""Webhook signing (and the README's verification snippet), callback URL checks."""

from __future__ import annotations

import re
import time
from pathlib import Path

import pytest

from jobs.webhooks import InvalidCallback, check_callback_url, sign, verify

README = Path(__file__).resolve().parents[3] / "README.md"
SECRET = "s3cret-s3cret-s3cret"


def test_signature_is_hmac_sha256_over_timestamp_dot_body() -> None:
    import hashlib
    import hmac

    body = b'{"id": "x"}'
    expected = hmac.new(SECRET.encode(), b"1700000000." + body, hashlib.sha256).hexdigest()
    assert sign(SECRET, 1700000000, body) == f"sha256={expected}"
    now = time.time()
    signature = sign(SECRET, int(now), body)
    assert verify(SECRET, str(int(now)), body, signature)
    assert not verify(SECRET, str(int(now)), body + b" ", signature)
    assert not verify("another-secret-000", str(int(now)), body, signature)
    assert not verify(SECRET, str(int(now) - 3600), body, sign(SECRET, int(now) - 3600, body))
    assert not verify(SECRET, "not-a-number", body, signature)


def test_the_readme_snippet_verifies_a_real_signature() -> None:
    text = README.read_text()
    snippet = re.search(r"```python\n(import hashlib, hmac, time\n.*?)```", text, re.S)
    assert snippet is not None, "README webhook verification snippet not found"
    namespace: dict = {}
    exec(snippet.group(1), namespace)  # noqa: S102 - our own README
    body, ts = b'{"status": "succeeded"}', int(time.time())
    headers = {"X-To2cad-Timestamp": str(ts), "X-To2cad-Signature": sign(SECRET, ts, body)}
    assert namespace["verify"](SECRET, headers, body)
    assert not namespace["verify"](SECRET, headers, body + b"x")


@pytest.mark.parametrize("url", [
    "http://127.0.0.1/x", "http://localhost:8080/x", "http://10.0.0.1/", "http://192.168.1.1/",
    "http://172.16.0.1/", "http://[::1]/", "http://169.254.169.254/", "http://0.0.0.0/",
    "http://[::ffff:127.0.0.1]/", "ftp://example.com/", "file:///etc/passwd", "http:///x",
    "http://user:pw@example.com/", "", "http://" + "a" * 3000 + ".com/",
    "http://no-such-host.invalid/",
])
def test_refused_callback_targets(url: str) -> None:
    with pytest.raises(InvalidCallback):
        check_callback_url(url, allow_private=False)


def test_allow_private_accepts_loopback_but_still_checks_the_scheme() -> None:
    assert check_callback_url("http://127.0.0.1:9000/hook", allow_private=True)
    with pytest.raises(InvalidCallback):
        check_callback_url("gopher://127.0.0.1/", allow_private=True)
    for url in ("http://127.0.0.1/\0hook", "http://127.0.0.1/a b", "http://127.0.0.1/\x7f",
                "http://127.0.0.1\0.example.com/"):  # NUL, space, DEL: even if private is ok
        with pytest.raises(InvalidCallback, match="control characters"):
            check_callback_url(url, allow_private=True)


def test_public_ip_literal_is_accepted() -> None:
    assert check_callback_url("https://93.184.216.34/hook", allow_private=False)
