"""The HTTP server's own refusals in the API's error format.

uvicorn answers a request its HTTP parser (h11) rejects itself, before the
application sees it, with a plain-text ``400 Invalid HTTP request received.``.
:class:`JsonErrorH11Protocol` sends the same refusal as
``{"error": {"code": "malformed_http", "message": ...}}``. The connection is
closed afterwards, as before: once the framing of a request is in doubt,
nothing later on that connection can be trusted to start where a request
starts. What cannot be answered in JSON is in docs/reliability.md (a
refusal after the application has started its response; requests uvicorn
drops before parsing).
"""

from __future__ import annotations

import json

import h11
from uvicorn.protocols.http.h11_impl import H11Protocol

MALFORMED_HTTP_BODY = json.dumps({"error": {
    "code": "malformed_http",
    "message": "The request is not valid HTTP/1.1 (request line, a header, Content-Length "
               "or the chunked framing); the connection is closed.",
}}, separators=(",", ":")).encode()


class JsonErrorH11Protocol(H11Protocol):
    """uvicorn's h11 protocol with its 400 for unparsable requests in JSON."""

    def send_400_response(self, msg: str) -> None:
        if self.conn.our_state not in (h11.IDLE, h11.SEND_RESPONSE):
            self.transport.close()  # a response already began: no second one on the wire
            return
        headers = [(b"content-type", b"application/json"), (b"connection", b"close"),
                   (b"content-length", str(len(MALFORMED_HTTP_BODY)).encode())]
        for data in (h11.Response(status_code=400, headers=headers, reason=b"Bad Request"),
                     h11.Data(data=MALFORMED_HTTP_BODY), h11.EndOfMessage()):
            output = self.conn.send(data)
            if output:
                self.transport.write(output)
        self.transport.close()
