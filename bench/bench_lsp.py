"""Does ``mdl lsp`` keep up?  A burst of rapid changes to a mid-size file, over the wire.

The server runs as a subprocess (``mdl lsp``, as an editor starts it); the bench plays the
client with raw JSON-RPC over its stdin and stdout and measures, in one run:

* ``start``: from the process's start to the first diagnostics of a small file;
* ``one``: the diagnostics of one change of the big file (one analysis, the reference);
* ``burst``: ``--changes`` changes sent ``--gap`` seconds apart, then the time from the
  last change to its diagnostics (the aim: within 1.5 x ``one``), and how many versions
  were published (the stale ones are skipped);
* ``hover``: a hover sent in the middle of the burst, answered from the last analysis
  (the aim: within 50 ms).

    python bench/bench_lsp.py                  # a 35 kB file, 20 changes 50 ms apart
    python bench/bench_lsp.py --kb 70 --changes 40 --gap 0.02
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def big_file(kb: int) -> str:
    """A valid problem of about ``kb`` kB: planar's laws and interrupts, many times over."""
    out = ["problem big\nconst M = 1\nconst delta = 0.75\n"
           "system continuous {\n  state x = [1, 1]\n  input u[2]\n  flow x' = u\n}\n"]
    i = 0
    while sum(map(len, out)) < kb * 1000:
        i += 1
        out.append(f"law a{i}: u = [[1, 0.1], [0, -1]] * x + [M * {i}, delta]\n"
                   f"law b{i}: u = [[-1, 0], [-0.2, 2]] * x\n"
                   f"interrupt p{i}[j in 1..5]: x[2]^2 < M * delta^j + {i}\n"
                   f"interrupt q{i}[j in 1..5]: x[1]^2 < M * delta^j\n"
                   f"modes (a{i}, p{i}[1..5]), (b{i}, q{i}[1..5])\n")
    out.append("cost {\n  terminal: norm(x)\n}\nlearn {\n  horizon: 2\n}\n")
    return "".join(out)


class Client:
    """The server process, and what it sends, by kind, with the time it arrived."""

    def __init__(self):
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
        self.started = time.perf_counter()
        self.proc = subprocess.Popen([sys.executable, "-m", "mdl", "lsp"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, env=env)
        self.answers: dict = {}
        self.published: list = []  # (time, uri, version)
        self.cond = threading.Condition()
        threading.Thread(target=self._read, daemon=True).start()
        self.next_id = 0

    def _read(self):
        out = self.proc.stdout
        while True:
            length = None
            while (line := out.readline()).strip():
                if line.lower().startswith(b"content-length"):
                    length = int(line.split(b":")[1])
            if length is None:
                return
            message = json.loads(out.read(length))
            with self.cond:
                now = time.perf_counter()
                if message.get("method") == "textDocument/publishDiagnostics":
                    self.published.append((now, message["params"]["uri"], message["params"].get("version")))
                elif "id" in message and "method" not in message:
                    self.answers[message["id"]] = (now, message)
                self.cond.notify_all()

    def send(self, method: str, params, request: bool = False):
        message = {"jsonrpc": "2.0", "method": method, "params": params}
        if request:
            self.next_id += 1
            message["id"] = self.next_id
        body = json.dumps(message).encode()
        self.proc.stdin.write(b"Content-Length: %d\r\n\r\n" % len(body) + body)
        self.proc.stdin.flush()
        return message.get("id")

    def wait(self, test, timeout: float = 600):
        with self.cond:
            if not self.cond.wait_for(test, timeout):
                raise TimeoutError("no answer")

    def published_at(self, uri: str, version: int) -> float:
        self.wait(lambda: any(u == uri and v == version for _, u, v in self.published))
        return next(t for t, u, v in self.published if u == uri and v == version)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--kb", type=int, default=35)
    ap.add_argument("--changes", type=int, default=20)
    ap.add_argument("--gap", type=float, default=0.05, help="seconds between two changes")
    args = ap.parse_args()
    c = Client()
    init = c.send("initialize", {"processId": None, "rootUri": None, "capabilities": {}}, request=True)
    c.wait(lambda: init in c.answers)
    c.send("initialized", {})
    small = "file:///bench/small.mdl"
    c.send("textDocument/didOpen", {"textDocument": {"uri": small, "languageId": "mdl", "version": 1,
                                                     "text": (ROOT / "programs" / "planar.mdl").read_text()}})
    start = c.published_at(small, 1) - c.started
    text = big_file(args.kb)
    uri = "file:///bench/big.mdl"
    c.send("textDocument/didOpen", {"textDocument": {"uri": uri, "languageId": "mdl", "version": 1, "text": text}})
    c.published_at(uri, 1)
    t0 = time.perf_counter()
    c.send("textDocument/didChange", {"textDocument": {"uri": uri, "version": 2},
                                      "contentChanges": [{"text": text + "// one\n"}]})
    one = c.published_at(uri, 2) - t0
    hover_at = args.changes // 2
    for k in range(args.changes):
        version = 3 + k
        c.send("textDocument/didChange", {"textDocument": {"uri": uri, "version": version},
                                          "contentChanges": [{"text": text + f"// change {k}\n"}]})
        if k == hover_at:
            sent = time.perf_counter()
            hid = c.send("textDocument/hover", {"textDocument": {"uri": uri}, "position": {"line": 8, "character": 5}},
                         request=True)
        last = time.perf_counter()
        time.sleep(args.gap)
    last_version = 2 + args.changes
    burst = c.published_at(uri, last_version) - last
    c.wait(lambda: hid in c.answers)
    hover = c.answers[hid][0] - sent
    versions = sorted({v for _, u, v in c.published if u == uri and v is not None and v > 2})
    print(f"file: {len(text) / 1000:.1f} kB; start to first diagnostics: {start:.2f} s")
    print(f"one analysis: {one:.2f} s; the last of {args.changes} changes {args.gap * 1000:.0f} ms apart: "
          f"{burst:.2f} s after it ({burst / one:.2f} x one); versions published: {len(versions)} of {args.changes}")
    print(f"a hover in the burst: {hover * 1000:.0f} ms")
    c.send("shutdown", None, request=True)
    c.send("exit", None)
    c.proc.wait(30)


if __name__ == "__main__":
    main()
