"""The wire and the lifecycle: messages read from stdin, every request answered.

pygls's own reader trusts what it reads: a lower-case ``content-length`` header is never
answered, a length of 10^15 asks for that much memory, one of 4·10^9 waits for bytes that
never come, and a message that does not fit its method's types is dropped unanswered.
This reader takes header names in any case, refuses a body past ``max_body`` bytes
without reading it (an error answer with a null id, then it looks for the next header),
and answers a request it cannot take with the protocol's error (ParseError,
InvalidRequest, InvalidParams, ServerNotInitialized) and a one-line message, never a
traceback.  The lifecycle is the protocol's: nothing but ``initialize`` before it, one
``initialize``, InvalidRequest for every request after ``shutdown``.
"""

from __future__ import annotations

import json
import re
import threading

from lsprotocol import types
from pygls.exceptions import JsonRpcException
from pygls.protocol import LanguageServerProtocol

PARSE_ERROR, INVALID_REQUEST, INVALID_PARAMS, NOT_INITIALIZED = -32700, -32600, -32602, -32002
MAX_HEADER_LINE = 4096  # bytes of one header line (a longer one is not a header)
_LENGTH = re.compile(rb"content-length[ \t]*:", re.IGNORECASE)


def read_messages(stream, deliver, refuse, max_body: int) -> None:
    """Read framed messages from ``stream`` until it ends: ``deliver(body)`` for each,
    ``refuse(why)`` for a frame that cannot be read (its body is not read: the next
    ``Content-Length`` header starts the next message)."""
    pending = b""  # the start of a header line found inside other text
    while True:
        length, broken = None, False
        while True:  # the header lines, up to an empty one
            line = pending or stream.readline(MAX_HEADER_LINE)
            pending = b""
            if not line:
                return
            if line in (b"\r\n", b"\n"):
                if length is not None or broken:
                    break
                continue  # blank lines between messages
            name, sep, value = line.partition(b":")
            if sep and name.strip().lower() == b"content-length":
                text = value.strip()
                length = int(text) if text.isdigit() and len(text) < 20 else None
                broken = length is None
            elif not sep or not name.strip().replace(b"-", b"").isalnum():
                found = _LENGTH.search(line)  # a header after a body that had no end of line
                if found is not None and found.start() > 0:
                    pending = line[found.start():]
                    continue
                refuse("not a message header")
                broken, length = True, None
        if broken or length is None:
            refuse("a message without a valid Content-Length header")
            continue
        if length > max_body:
            refuse(f"a message of {length} bytes is past the server's limit of {max_body}")
            continue
        body = _read(stream, length)
        if body is None:
            return
        deliver(body)


def _read(stream, n: int) -> bytes | None:
    """``n`` bytes (fewer: the stream ended, None)."""
    chunks, left = [], n
    while left > 0:
        chunk = stream.read(min(left, 1 << 20))
        if not chunk:
            return None
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


class Writer:
    """Messages out, one whole message at a time (answers are sent from several threads)."""

    def __init__(self, stream):
        self.stream = stream
        self.lock = threading.Lock()

    def write(self, data: bytes) -> None:
        with self.lock:
            self.stream.write(data)
            self.stream.flush()

    def close(self) -> None:
        with self.lock:
            self.stream.close()


class Protocol(LanguageServerProtocol):
    """pygls's protocol with the checks of the wire and the lifecycle (module docstring)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.initialized = False

    def error(self, msg_id, code: int, message: str) -> None:
        self._send_data({"jsonrpc": "2.0", "id": msg_id, "error": {"code": code, "message": message}})

    def receive(self, body: bytes) -> None:
        """One message's body: checked, then handled by pygls."""
        try:
            message = json.loads(body)
        except (ValueError, RecursionError):  # not JSON (or UTF-8), or nested past Python's stack
            self.error(None, PARSE_ERROR, "the message is not JSON")
            return
        if not isinstance(message, dict) or message.get("jsonrpc") != "2.0":
            self.error(None, INVALID_REQUEST, "not a JSON-RPC 2.0 message")
            return
        method, msg_id = message.get("method"), message.get("id")
        request = "id" in message and "method" in message
        if "method" in message and not isinstance(method, str) or request and not _is_id(msg_id):
            self.error(msg_id if _is_id(msg_id) else None, INVALID_REQUEST, "a request needs a method and an id")
            return
        refusal = self._refusal(method, request)
        if refusal is not None:
            if request:
                self.error(msg_id, *refusal)
            return
        try:
            structured = self.structure_message(message)
        except JsonRpcException:
            if request:
                self.error(msg_id, INVALID_PARAMS, f"invalid params for {method}")
            return
        self.handle_message(structured)
        if method == types.INITIALIZE:
            self.initialized = True

    def _refusal(self, method, request: bool):
        """(code, message) refusing a message in this state of the lifecycle, or None."""
        if method is None or method == types.EXIT:
            return None
        if not self.initialized and method != types.INITIALIZE:
            return NOT_INITIALIZED, "the server is not initialized: send initialize first"
        if self.initialized and method == types.INITIALIZE:
            return INVALID_REQUEST, "the server is initialized already"
        if self._shutdown:
            return INVALID_REQUEST, "the server is shut down: only exit is taken"
        return None

    def _send_response(self, msg_id, result=None, error=None):
        """An answer; an error's data (pygls puts a traceback there) is not sent."""
        if error is not None and error.data is not None:
            error = types.ResponseError(code=error.code, message=str(error.message).split("\n")[0][:300])
        super()._send_response(msg_id, result, error)


def _is_id(value) -> bool:
    return isinstance(value, (str, int)) and not isinstance(value, bool)


__all__ = ["Protocol", "Writer", "read_messages"]
