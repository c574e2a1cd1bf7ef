"""The language server's wire and lifecycle under hostile clients (issue 30, items 4 and 5):
``mdl lsp`` as a subprocess fed raw bytes.  Every request is answered (an error for a bad
one, never with a traceback), the server does not die or hang, and it shows no file that
``mdl check`` would not read."""

from __future__ import annotations

import json
import os
import queue
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytest.importorskip("pygls")

ROOT = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
PLANAR = (ROOT / "programs" / "planar.mdl").read_text()
WAIT = 60  # seconds for an answer: the machine is shared; a hang shows as a timeout


class Wire:
    """A server process and the messages it sends, read in a thread."""

    def __init__(self):
        self.proc = subprocess.Popen([sys.executable, "-m", "mdl", "lsp"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=ENV)
        self.inbox: queue.Queue = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()
        self.ids = iter(range(1, 10**6))
        self.answers: dict = {}  # responses read while waiting for another

    def _read(self):
        out = self.proc.stdout
        while True:
            length = None
            while True:
                line = out.readline()
                if not line:
                    self.inbox.put(None)
                    return
                if line.strip() == b"":
                    break
                name, _, value = line.partition(b":")
                if name.strip().lower() == b"content-length":
                    length = int(value)
            self.inbox.put(json.loads(out.read(length)))

    def raw(self, data: bytes) -> None:
        self.proc.stdin.write(data)
        self.proc.stdin.flush()

    def send(self, message: dict, header: str = "Content-Length") -> None:
        body = json.dumps(message).encode()
        self.raw(f"{header}: {len(body)}\r\n\r\n".encode() + body)

    def request(self, method: str, params=None, **extra) -> int:
        msg_id = next(self.ids)
        message = {"jsonrpc": "2.0", "id": msg_id, "method": method, **extra}
        if params is not None:
            message["params"] = params
        self.send(message)
        return msg_id

    def notify(self, method: str, params=None) -> None:
        self.send({"jsonrpc": "2.0", "method": method, **({"params": params} if params is not None else {})})

    def answer(self, msg_id, timeout: float = WAIT) -> dict:
        """The response to ``msg_id`` (notifications and the server's requests skipped)."""
        end = time.monotonic() + timeout
        while msg_id not in self.answers:
            message = self.inbox.get(timeout=max(0.01, end - time.monotonic()))
            assert message is not None, "the server ended"
            if "method" not in message:
                self.answers[message.get("id")] = message
        message = self.answers.pop(msg_id)
        assert "traceback" not in json.dumps(message).lower(), message
        return message

    def initialize(self, **capabilities) -> dict:
        got = self.answer(self.request("initialize", {"processId": None, "rootUri": None,
                                                      "capabilities": capabilities}))
        self.notify("initialized", {})
        return got

    def open(self, uri: str, text: str, version: int = 1) -> None:
        self.notify("textDocument/didOpen", {"textDocument": {"uri": uri, "languageId": "mdl", "version": version,
                                                              "text": text}})

    def close(self):
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(10)


@pytest.fixture
def wire():
    w = Wire()
    yield w
    w.close()


def hover(w: Wire, uri: str, line, character) -> dict:
    return w.answer(w.request("textDocument/hover", {"textDocument": {"uri": uri},
                                                     "position": {"line": line, "character": character}}))


@pytest.mark.slow
def test_framing_any_header_case_and_lengths_past_the_limit(wire):
    body = json.dumps({"jsonrpc": "2.0", "id": 1, "method": "initialize",
                       "params": {"processId": None, "rootUri": None, "capabilities": {}}}).encode()
    wire.raw(b"content-length: %d\r\n\r\n" % len(body) + body)  # header names are case-insensitive
    assert "capabilities" in wire.answer(1)["result"]
    for length in (b"1000000000000000", b"4000000000", b"abc", b"-5"):
        wire.raw(b"Content-Length: " + length + b"\r\n\r\n{}")  # refused unread: no memory, no wait
        refusal = wire.answer(None)
        assert refusal["error"]["code"] in (-32600, -32700)
    wire.raw(b"Content-Length: 3\r\n\r\nabc")  # not JSON
    assert wire.answer(None)["error"]["code"] == -32700
    assert wire.answer(wire.request("shutdown"))["result"] is None  # still answering
    wire.notify("exit")
    assert wire.proc.wait(WAIT) == 0


@pytest.mark.slow
def test_lifecycle_every_request_answered(wire):
    early = wire.answer(wire.request("textDocument/hover", {"textDocument": {"uri": "file:///x.mdl"},
                                                           "position": {"line": 0, "character": 0}}))
    assert early["error"]["code"] == -32002  # ServerNotInitialized
    assert wire.answer(wire.request("initialize"))["error"]["code"] == -32602  # no params
    assert wire.answer(wire.request("initialize", {"processId": "x", "capabilities": 5}))["error"]["code"] == -32602
    wire.initialize()
    assert wire.answer(wire.request("initialize", {"processId": None, "rootUri": None, "capabilities": {}}))[
        "error"]["code"] == -32600  # once only
    uri = "file:///nonexistent/p.mdl"
    wire.open(uri, PLANAR)
    for position in ({"line": 2**31, "character": 0}, {"line": 0, "character": 2**53}, {"line": -1, "character": 0},
                     {"line": "a", "character": 0}, None):
        for method in ("textDocument/hover", "textDocument/definition", "textDocument/completion",
                       "textDocument/references"):
            params = {"textDocument": {"uri": uri}, "position": position, "context": {"includeDeclaration": True}}
            got = wire.answer(wire.request(method, params))
            assert "result" in got or got["error"]["code"] == -32602, got
    spaced = "file:///nonexistent/with%20space/p.mdl"  # pygls keeps documents by the unquoted URI
    wire.open(spaced, PLANAR)
    assert "law k1" in hover(wire, spaced, 13, 4)["result"]["contents"]["value"]
    big = {"line": 2**31 - 1, "character": 2**31 - 1}  # in range of the protocol's integers, past the text
    assert hover(wire, uri, **big)["result"] is None
    for bad in ("file:///tmp/a%00b.mdl", "file:///" + "a" * 5000 + ".mdl", "file:///tmp/" + "b/" * 3000 + "c.mdl"):
        assert hover(wire, bad, 0, 0)["result"] is None
        got = wire.answer(wire.request("workspace/executeCommand", {"command": "mdl.run", "arguments": [bad, "p"]}))
        assert got["result"]["status"] == "error"
        wire.open(bad, PLANAR)
        assert "result" in hover(wire, bad, 0, 0)
    assert wire.answer(wire.request("shutdown"))["result"] is None
    assert wire.answer(wire.request("textDocument/hover", {"textDocument": {"uri": uri},
                                                          "position": {"line": 0, "character": 0}}))[
        "error"]["code"] == -32600  # InvalidRequest after shutdown
    assert wire.answer(wire.request("shutdown"))["error"]["code"] == -32600
    wire.notify("exit")
    assert wire.proc.wait(WAIT) == 0


LONG_RUN = """system continuous { state x = 1 input u flow x' = u }
law k: u = 0.000001
interrupt never: x > 1e9
program p = (k, never)
simulate { time_limit: 1e300 }
cost { terminal: x^2 }
"""


@pytest.mark.slow
def test_shutdown_and_exit_while_a_run_lens_runs(wire, tmp_path):
    wire.initialize()
    uri = (tmp_path / "long.mdl").as_uri()
    wire.open(uri, LONG_RUN)
    running = wire.request("workspace/executeCommand", {"command": "mdl.run", "arguments": [uri, "p"]})
    time.sleep(2)
    assert wire.answer(wire.request("shutdown"))["result"] is None  # no "dictionary changed size"
    got = wire.answer(running)  # the run is stopped, answered
    assert "result" in got or "error" in got
    started = time.monotonic()
    wire.notify("exit")
    assert wire.proc.wait(WAIT) == 0 and time.monotonic() - started < 15


@pytest.mark.slow
def test_exit_ends_the_process_while_a_run_lens_runs(wire, tmp_path):
    wire.initialize()
    uri = (tmp_path / "long.mdl").as_uri()
    wire.open(uri, LONG_RUN)
    wire.request("workspace/executeCommand", {"command": "mdl.run", "arguments": [uri, "p"]})
    time.sleep(2)
    started = time.monotonic()
    wire.notify("exit")
    assert wire.proc.wait(WAIT) == 1 and time.monotonic() - started < 15  # 1: no shutdown first


@pytest.mark.slow
def test_the_server_shows_only_files_mdl_check_reads(wire, tmp_path):
    """Links, hover and definition follow the include rules of ``mdl check``, a link judged by
    its target; an unopened file is read only if it is such an include."""
    (tmp_path / "secret.txt").write_text("const SECRET = 42\n")
    (tmp_path / "peek.mdl").symlink_to(tmp_path / "secret.txt")
    (tmp_path / "ok.mdl").write_text("const A = 1\n")
    text = 'include "/etc/passwd"\ninclude "secret.txt"\ninclude "peek.mdl"\ninclude "ok.mdl"\n' + PLANAR
    wire.initialize()
    uri = (tmp_path / "main.mdl").as_uri()
    wire.open(uri, text)
    links = wire.answer(wire.request("textDocument/documentLink", {"textDocument": {"uri": uri}}))["result"]
    assert [k["target"] for k in links] == [(tmp_path / "ok.mdl").as_uri()]
    for line in range(3):
        got = wire.answer(wire.request("textDocument/definition", {"textDocument": {"uri": uri},
                                                                  "position": {"line": line, "character": 12}}))
        assert got["result"] in (None, []), got
    peek = (tmp_path / "peek.mdl").as_uri()
    for method in ("textDocument/hover", "textDocument/documentSymbol", "textDocument/semanticTokens/full"):
        params = {"textDocument": {"uri": peek}, "position": {"line": 0, "character": 7}}
        got = wire.answer(wire.request(method, params))["result"]
        assert "SECRET" not in json.dumps(got) and got in (None, [], {"data": [], "resultId": got and got.get(
            "resultId")}), got


@pytest.mark.slow
def test_a_burst_of_changes_to_a_file_of_many_errors_keeps_the_server_answering(wire, tmp_path):
    text = PLANAR + "".join(f"law b{j}: u = zz{j}\n" for j in range(400))
    wire.initialize()
    uri = (tmp_path / "errors.mdl").as_uri()
    wire.open(uri, text)
    for version in range(2, 32):
        wire.notify("textDocument/didChange", {"textDocument": {"uri": uri, "version": version},
                                               "contentChanges": [{"text": text + f"// {version}\n"}]})
    started = time.monotonic()
    got = wire.answer(wire.request("textDocument/documentSymbol", {"textDocument": {"uri": uri}}), timeout=20)
    assert got["result"] and time.monotonic() - started < 20
