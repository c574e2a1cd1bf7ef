"""Exploration on a Ray cluster: the expansion of each frontier as Ray tasks.

The costly part of learning is the expansion: running every mode from every state of a
frontier (three quarters of the time of the planar problem at N = 8). Its result for a
state does not depend on the other states of its batch, so a frontier is cut into batches
of thousands of (state, mode) pairs and each batch is a Ray task. The merge of the end
states, the ids they get and everything after (DP, Q-learning, the program) stay in this
process, in the order of the batches: the graph, the program and every byte of output are
those of a run in one process.

A task is a pure function of its batch, so Ray runs it again when its worker is lost
(``max_retries``) and no state is lost or doubled. A worker process builds each model's
compiled form once (the simulation core itself comes from the object files of the
installation) and keeps it for the tasks that follow.

Ray is the ``ray`` extra; ``--cluster ray`` connects to the cluster that ``RAY_ADDRESS``
names, or starts a local one (``ray.init()``'s default); ``--cluster ray://HOST:PORT``
names one by its client address.
"""

from __future__ import annotations

import hashlib
import pickle
import re
import socket
import threading
import time
import warnings
from urllib.parse import urlsplit

import numpy as np

from ..base.environment import read
from ..base.errors import MdlError, MdlRuntimeError, UsageError
from ..base.shown import printable
from ..base.stopping import CLUSTER_FAULT, INTERRUPTED, Budget, Stop

RETRIES = 3  # runs of a task whose worker was lost, before the cluster is said to fail
REACH_SECONDS = 5.0  # to open a connection to a named cluster before saying it is unreachable
POLL_SECONDS = 0.1  # how often a wait for the cluster looks at the budget (Ctrl-C, --time-limit)

# Each worker process: compiled models by digest (a model's tasks reuse its compiled form).
_COMPILED: dict[str, object] = {}


class ClusterFault(Stop):
    """The cluster failed mid-exploration (a worker lost past its retries, memory
    exhausted on a node): learning stops with the best program of the layers finished."""

    reason = CLUSTER_FAULT


def compiled(digest: str, model):
    """This worker's compiled form of the model with that digest, built on its first task."""
    from ..sim.core import threads
    from .product import build

    system = _COMPILED.get(digest)
    if system is None:
        # One thread per worker: Ray runs a worker per CPU, and the core's threads on each
        # would oversubscribe the node (the worker processes of one machine do the same).
        threads.set_threads(1)
        system = _COMPILED[digest] = build(model)
    return system


def expand_task(digest: str, model_and_sim, X: np.ndarray):
    """The Ray task: every mode from every row of X, by this worker's compiled model."""
    from .expand import expand_chunk

    model, sim = model_and_sim
    return expand_chunk(compiled(digest, model), X, tuple(range(len(model.modes))), sim)


ADDRESS = "a Ray address: HOST:PORT or ray://HOST:PORT (a port from 1 to 65535), auto or local"


def host_port(address: str) -> tuple[str, int]:
    """(host, port) of ``HOST:PORT`` or ``ray://HOST:PORT``; ValueError for anything else
    (a port that is not a number from 1 to 65535, a path, a user)."""
    parts = urlsplit(address if "://" in address else f"gcs://{address}")
    port = parts.port  # ValueError itself for a port past 65535 or not a number
    if parts.scheme not in ("ray", "gcs") or not re.fullmatch(r"[\w.:-]+", parts.hostname or "", re.ASCII) \
            or not port or parts.username is not None or parts.path or parts.query or parts.fragment:
        raise ValueError(address)
    return parts.hostname, port


def ray_address(text: str) -> str:
    """``text`` when it is an address ``ray.init`` takes (``ADDRESS``); ValueError else."""
    if text not in ("auto", "local"):
        host_port(text)
    return text


def parse_cluster(spec: str) -> str | None:
    """The address ``ray.init`` is given: None for ``ray`` (RAY_ADDRESS, else a local
    cluster), ``ray://HOST:PORT`` as it is; anything else is a usage error."""
    if spec == "ray":
        return None
    try:
        if isinstance(spec, str) and spec.startswith("ray://") and host_port(spec):
            return spec
    except ValueError:
        pass
    raise UsageError(f"'{printable(str(spec))}' is not a cluster: use ray (RAY_ADDRESS, or a local cluster) or "
                     "ray://HOST:PORT (a port from 1 to 65535)")


def _check_reachable(address: str, budget: Budget | None) -> None:
    """A named cluster that does not answer is one line at once, not minutes of retries."""
    if address in ("auto", "local"):
        return
    seconds = REACH_SECONDS
    if budget is not None and budget.deadline is not None:
        seconds = max(0.1, min(seconds, budget.deadline - time.monotonic()))
    try:
        with socket.create_connection(host_port(address), timeout=seconds):
            pass
    except OSError as err:
        raise MdlRuntimeError(f"cannot reach the Ray cluster at {address}: {err.strerror or err}") from None


def init_ray(ray, address: str | None) -> None:
    """ray.init, once more for a client address: the cluster's client server starts a
    process per client, and a busy head can miss its own start-up timeout once."""
    options = dict(address=address, logging_level="ERROR", log_to_driver=False, include_dashboard=False)
    if address is None or not address.startswith("ray://"):
        ray.init(**options)
        return
    try:
        ray.init(**options)
    except ConnectionError:  # (ConnectionAbortedError: "Initialization failure from server")
        ray.shutdown()  # whatever half of the first connection was made
        time.sleep(1.0)
        ray.init(**options)


def _waited(start, target: str | None, budget: Budget | None) -> None:
    """``start()`` (the connection) in a thread of its own, waited for while the budget
    is looked at every ``POLL_SECONDS``: a cluster that accepts the connection and never
    answers holds Ray's client for a minute, past any --time-limit and Ctrl-C."""
    done, failed = threading.Event(), []

    def run() -> None:
        try:
            # Ray warns of its own timeout before it raises it: the error says it, once.
            warnings.filterwarnings("ignore", message="Ray Client connection timed out")
            start()
        except BaseException as err:  # noqa: BLE001 - handed to the waiting thread, which raises it
            failed.append(err)
        finally:
            done.set()

    threading.Thread(target=run, name="mdl-ray-connect", daemon=True).start()
    while not done.wait(POLL_SECONDS):
        why = None if budget is None else budget.reason()
        if why == INTERRUPTED:
            raise KeyboardInterrupt
        if why is not None:
            raise MdlRuntimeError(f"cannot reach the Ray cluster{f' at {target}' if target else ''}: no answer "
                                  f"before {budget.why()}")
    if failed:
        raise failed[0]


def connect(address: str | None, budget: Budget | None = None):
    """The ``ray`` module, connected to the cluster (``parse_cluster``'s address), or a
    one-line error: Ray missing, a cluster that cannot be reached or started, or that
    does not answer before the budget runs out; a RAY_ADDRESS that is not an address is
    a usage error."""
    target = address or read("RAY_ADDRESS", ray_address, ADDRESS)
    try:
        import ray
    except ImportError:
        raise MdlRuntimeError("--cluster ray needs the ray extra: pip install 'mdl[ray]'") from None
    if target:
        _check_reachable(target, budget)
    try:
        if not ray.is_initialized():
            _waited(lambda: init_ray(ray, address), target, budget)
    except Exception as err:  # noqa: BLE001 - ray's own errors: connection, version, client
        if isinstance(err, MdlError):
            raise
        raise MdlRuntimeError(f"cannot start or reach the Ray cluster{f' at {target}' if target else ''}: "
                              f"{str(err).splitlines()[0] if str(err) else type(err).__name__}") from None
    return ray


def shipped(ray, model, sim) -> tuple[str, object]:
    """(digest, object ref) of the checked model and its settings, put once in the
    cluster's store: every task gets the reference, and a worker compiles by the digest."""
    blob = pickle.dumps((model, sim))
    return hashlib.sha256(blob).hexdigest(), ray.put((model, sim))


def fault(ray, err) -> "ClusterFault":
    """The ClusterFault of one of Ray's failures (None for any other error)."""
    kinds = (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError, ray.exceptions.OutOfMemoryError,
             ray.exceptions.RaySystemError, ray.exceptions.ObjectLostError)
    if not isinstance(err, kinds):
        return None
    cause = getattr(err, "cause", None) or err  # a task's own error: what it raised, not Ray's wrapper
    detail = re.sub(r"\x1b\[[0-9;]*m", "", str(cause)).strip().splitlines()
    return ClusterFault(f"the Ray cluster failed ({type(cause).__name__}: {detail[0] if detail else 'no detail'}) "
                        f"after {RETRIES} retries of a task")


def gathered(ray, refs, budget: Budget | None = None, poll: float = POLL_SECONDS):
    """``ray.get(refs)``, with Ray's failures (past the retries) said as a ClusterFault (the
    one translation of Ray's errors); with a ``budget``, a stop it calls for (Ctrl-C, the
    time limit) ends the wait every ``poll`` seconds, the tasks left to finish on their own."""
    try:
        if budget is not None:
            pending = refs if isinstance(refs, list) else [refs]
            while pending:
                _, pending = ray.wait(pending, num_returns=len(pending), timeout=poll)
                budget.check()
        return ray.get(refs)
    except Exception as err:  # noqa: BLE001 - which of Ray's errors: fault() decides, the rest go on
        failed = fault(ray, err)
        if failed is None:
            raise
        raise failed from None


class RayFarm:
    """Expansion batches as Ray tasks (the interface of ``Explorer``'s worker pools)."""

    def __init__(self, model, sim, address: str | None = None, task=None, budget: Budget | None = None):
        ray = self._ray = connect(address, budget)
        self.workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self._digest, self._model = shipped(ray, model, sim)
        self._task = ray.remote(max_retries=RETRIES, retry_exceptions=False)(task or expand_task)

    def expand(self, parts: list[np.ndarray]):
        """The Expansion of each part, in order (a list: all parts run at once)."""
        return gathered(self._ray, [self._task.remote(self._digest, self._model, X) for X in parts])

    def close(self) -> None:
        """Nothing to stop: the cluster outlives the learning (a local one ends with this process)."""


__all__ = ["ClusterFault", "RayFarm", "gathered", "parse_cluster"]
