"""Independent tasks (stress episodes, evaluation episodes, training seeds) run serially or as Ray tasks.

:func:`map_tasks` is the one way the project fans work out. ``jobs=1`` without an address runs the tasks one
after another in this process and never imports Ray. Otherwise every task is a Ray task of one CPU: on a local
Ray instance started here with ``jobs`` CPUs (quietly: no dashboard, worker logs not forwarded) and shut down
afterwards, or on the cluster at ``address`` (``ray start --head`` on one machine, ``ray start --address``
on the others; docs/stress.md). Results come back in the order of the inputs, so a run's output does not
depend on which worker finished first: a task must be a pure function of its argument (every random number
seeded from it) for Ray and serial runs to agree exactly.

A cluster address is checked before anything is written (:func:`check_address`, called by :func:`check_jobs`):
``auto`` must find a running cluster, and the head's GCS port must accept a connection and answer a Ray GCS
call, each within a few seconds, or the command ends with one ``--ray-address:`` line. Joining a cluster,
``ray.init`` runs in a helper thread that this process waits for in short slices, so Ctrl-C (or SIGTERM)
interrupts it at once, and a connection that never completes ends after :data:`RAY_INIT_TIMEOUT_S`. Workers
of a cluster import this process's copy of the package: when it runs from a source checkout (not from
site-packages) the tasks' runtime environment puts that checkout's source directory first on ``PYTHONPATH``
(otherwise a worker imports whatever its node's Python finds, e.g. another checkout's editable install), so
every machine needs the same checkout at the same path; an installed package needs the same install on every
machine.
"""
from __future__ import annotations

import logging
import os
import pathlib
import signal
import socket
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

from tendency.errors import ConfigError

T = TypeVar("T")
R = TypeVar("R")

log = logging.getLogger(__name__)

PROBE_TIMEOUT_S = 3.0  # [s] for the TCP connection to the head's GCS port, and again for its first answer
LOCAL_NODE_IP = "127.0.0.1"  # the address a local Ray (--jobs N without --ray-address) binds its processes to
RAY_INIT_TIMEOUT_S = 20.0  # [s] for ray.init once the GCS answered (a cluster joins in about a second)
_GCS_METHOD = "/ray.rpc.NodeInfoGcsService/GetClusterId"  # the first call a Ray driver makes to the GCS


def check_jobs(jobs: int, address: str | None = None) -> None:
    """Refuse ``jobs < 1``, a Ray address where Ray is not installed, and a cluster address that does not
    answer (:func:`check_address`), one line each."""
    if jobs < 1:
        raise ConfigError(f"--jobs: must be >= 1, got {jobs}")
    if uses_ray(jobs, address):
        try:
            import ray  # noqa: F401
        except ImportError:
            raise ConfigError("--jobs/--ray-address: Ray is not installed (pip install ray); "
                              "or run serially with --jobs 1") from None
    if address is not None:
        check_address(address)


def resolve_address(address: str) -> tuple[str, int]:
    """``(host, port)`` of the cluster ``address`` names: ``HOST:PORT``, ``ray://HOST:PORT`` (Ray Client) or
    ``auto`` (``RAY_ADDRESS``, else the cluster last started on this machine with ``ray start``, as Ray finds it)."""
    text = address.strip()
    if not text:
        raise ConfigError("--ray-address: empty; give HOST:PORT (the head's --port, default 6379) or auto")
    if text.startswith("ray://"):
        text = text[len("ray://"):]
    elif text == "auto" or ":" not in text:
        try:
            found = _ray_finds(text)
        except ConnectionError:
            raise ConfigError("--ray-address: auto: no running Ray cluster found on this machine (none started "
                              "with `ray start --head`, RAY_ADDRESS unset); start one or give HOST:PORT") from None
        except (ValueError, OSError):
            found = None
        if found is None:
            raise ConfigError(f"--ray-address: '{address}' is not HOST:PORT, ray://HOST:PORT or auto")
        text = found
    host, _, port_text = text.rpartition(":")
    host = host.strip("[]")
    try:
        port = int(port_text)
    except ValueError:
        port = -1
    if not host or not 0 < port < 65536:
        raise ConfigError(f"--ray-address: '{address}' is not HOST:PORT, ray://HOST:PORT or auto")
    return host, port


def _ray_finds(text: str) -> str | None:
    """The ``host:port`` Ray itself would join for ``auto`` (its own lookup, where this Ray version has it:
    ``RAY_ADDRESS``, the last ``ray start`` on this machine, any GCS process running here); ConnectionError if
    there is none."""
    try:
        from ray._private.services import canonicalize_bootstrap_address
    except ImportError:  # a Ray without that helper: RAY_ADDRESS, then the file `ray start --head` writes
        found = os.environ.get("RAY_ADDRESS") or None
        if found is None and text == "auto":
            path = pathlib.Path(os.environ.get("RAY_TMPDIR", "/tmp")) / "ray" / "ray_current_cluster"
            found = path.read_text().strip() if path.is_file() else None
            if not found:
                raise ConnectionError("no running Ray cluster") from None
        return found
    return canonicalize_bootstrap_address(text)


def check_address(address: str, timeout_s: float = PROBE_TIMEOUT_S) -> tuple[str, int]:
    """Fail fast, with one ``--ray-address:`` line, unless the cluster's GCS port at ``address`` accepts a TCP
    connection and answers a Ray GCS call, within ``timeout_s`` each. Returns ``(host, port)``."""
    host, port = resolve_address(address)
    where = f"{host}:{port}" + ("" if address.strip().endswith(f"{host}:{port}") else f" (from '{address}')")
    try:
        socket.create_connection((host, port), timeout=timeout_s).close()
    except socket.timeout:
        raise ConfigError(f"--ray-address: no answer from {where} within {timeout_s:g} s; is the cluster's head "
                          "running (ray start --head) and the port open?") from None
    except ConnectionRefusedError:
        raise ConfigError(f"--ray-address: nothing listens at {where} (connection refused); start the cluster "
                          "(ray start --head --port PORT) or correct the address") from None
    except OSError as exc:
        raise ConfigError(f"--ray-address: cannot reach {where}: {exc.strerror or exc}") from None
    status = _gcs_call_status(host, port, timeout_s)
    if status is not None and status.name in ("UNIMPLEMENTED", "UNAVAILABLE", "DEADLINE_EXCEEDED", "INTERNAL"):
        raise ConfigError(f"--ray-address: {where} accepts connections but does not answer as a Ray cluster's GCS "
                          f"({status.name}); give the head's port (ray start --head --port, default 6379)")
    return host, port


def _gcs_call_status(host: str, port: int, timeout_s: float):
    """The gRPC status of one ``GetClusterId`` call to a Ray GCS at ``host:port`` (raw bytes, no token: a Ray
    GCS answers OK, or UNAUTHENTICATED where the cluster uses token authentication; a gRPC server that is not
    Ray answers UNIMPLEMENTED); None where grpc is not importable."""
    try:
        import grpc
    except ImportError:
        return None
    target = f"[{host}]:{port}" if ":" in host else f"{host}:{port}"
    with grpc.insecure_channel(target) as channel:
        call = channel.unary_unary(_GCS_METHOD, request_serializer=None, response_deserializer=None)
        try:
            call(b"", timeout=timeout_s)
        except grpc.RpcError as exc:
            return exc.code()
    return grpc.StatusCode.OK


def worker_runtime_env() -> dict[str, Any] | None:
    """The runtime environment that makes a cluster's workers import this process's copy of the package: its
    source directory first on ``PYTHONPATH`` when it runs from a checkout; None for an installed package."""
    import tendency

    root = pathlib.Path(tendency.__file__).resolve().parent.parent
    if root.name in ("site-packages", "dist-packages"):
        return None
    return {"env_vars": {"PYTHONPATH": str(root)}}


def uses_ray(jobs: int, address: str | None) -> bool:
    """Whether :func:`map_tasks` with these settings runs on Ray."""
    return jobs > 1 or address is not None


def map_tasks(fn: Callable[[T], R], items: Sequence[T], *, jobs: int = 1, address: str | None = None,
              on_result: Callable[[int, R], None] | None = None) -> list[R]:
    """``[fn(item) for item in items]``, serially (``jobs == 1``, no address) or as Ray tasks.

    ``on_result(index, result)`` is called in this process as each task finishes (in completion order; the
    returned list is in input order). A task that raises makes this raise (the other results are lost).
    """
    items = list(items)
    if not uses_ray(jobs, address):
        results = []
        for k, item in enumerate(items):
            results.append(fn(item))
            if on_result is not None:
                on_result(k, results[-1])
        return results
    with ray_session(jobs, address) as ray:
        remote = ray.remote(num_cpus=1, max_retries=0)(fn)
        refs = [remote.remote(item) for item in items]
        index = {ref: k for k, ref in enumerate(refs)}
        results: list[Any] = [None] * len(refs)
        pending = list(refs)
        try:
            while pending:
                # a timeout, so that this process's signal handlers run while it waits
                done, pending = ray.wait(pending, num_returns=1, timeout=1.0)
                for ref in done:
                    k = index[ref]
                    results[k] = ray.get(ref)
                    if on_result is not None:
                        on_result(k, results[k])
        except BaseException:  # Ctrl-C or a failed task: the other tasks are not left running
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
        return results


class ray_session:
    """Context manager: the Ray module, initialised for this run (and shut down after it, if started here).

    An already initialised Ray (a caller's, a test's) is used as it is and left running."""

    def __init__(self, jobs: int, address: str | None = None) -> None:
        self.jobs, self.address = jobs, address
        self._started = False
        self._sigterm: Any = None

    def __enter__(self):
        import ray

        if not ray.is_initialized():
            # Ray's usage-statistics prompt and its worker log forwarding would be noise on the CLI's stderr.
            os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
            kwargs: dict[str, Any] = dict(include_dashboard=False, log_to_driver=False,
                                          logging_level=logging.ERROR, configure_logging=True)
            in_main_thread = threading.current_thread() is threading.main_thread()
            before = signal.getsignal(signal.SIGTERM) if in_main_thread else None
            if in_main_thread and not (callable(before) and before is not signal.default_int_handler):
                signal.signal(signal.SIGTERM, _sigterm_as_interrupt)  # while ray.init runs, too
            try:
                if self.address is not None:
                    runtime_env = worker_runtime_env()
                    _init_interruptibly(ray, self.address, RAY_INIT_TIMEOUT_S, address=self.address,
                                        **({"runtime_env": runtime_env} if runtime_env else {}), **kwargs)
                else:  # starting a local Ray needs the main thread (from a helper thread its GCS never comes up)
                    # on the loopback address: a local Ray's processes talk to each other only on this machine
                    ray.init(num_cpus=self.jobs, _node_ip_address=LOCAL_NODE_IP, **kwargs)
            except BaseException:
                if in_main_thread and before is not None:
                    signal.signal(signal.SIGTERM, before)
                raise
            self._started = True
            if in_main_thread:
                # Ray's driver answers SIGTERM with a stack dump and an abort; keep the caller's handler (a
                # training run's stop file), or make SIGTERM an interrupt like Ctrl-C, so that the tasks are
                # cancelled, Ray is shut down and the command ends with its one-line "interrupted".
                custom = callable(before) and before is not signal.default_int_handler
                signal.signal(signal.SIGTERM, before if custom else _sigterm_as_interrupt)
                self._sigterm = before
        return ray

    def __exit__(self, *exc) -> bool:
        if self._started:
            import ray

            ray.shutdown()
            if self._sigterm is not None:
                signal.signal(signal.SIGTERM, self._sigterm)
        return False


def _sigterm_as_interrupt(signum, frame) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def _init_interruptibly(ray, cluster: str, timeout_s: float = RAY_INIT_TIMEOUT_S, **kwargs) -> None:
    """``ray.init(**kwargs)`` joining the cluster at ``cluster`` in a helper thread, waited for in short slices:
    Ray's connection loop runs in C++ and would hold off Ctrl-C until it gives up. A cluster that has not let
    this process join within ``timeout_s``, or refuses it, is one ``--ray-address:`` line."""
    box: dict[str, Any] = {}

    def target() -> None:
        try:
            box["context"] = ray.init(**kwargs)
        except BaseException as exc:  # noqa: BLE001 - handed to the waiting thread
            box["error"] = exc

    thread = threading.Thread(target=target, name="ray-init", daemon=True)
    started = time.monotonic()
    thread.start()
    while thread.is_alive():
        thread.join(0.1)  # Ctrl-C and SIGTERM (as KeyboardInterrupt) arrive between the slices
        if thread.is_alive() and time.monotonic() - started > timeout_s:
            raise ConfigError(f"--ray-address: {cluster} answered, but Ray did not connect within {timeout_s:g} s; "
                              "check the cluster (ray status) and that its Ray version is this one's "
                              f"({ray.__version__})")
    error = box.get("error")
    if error is None:
        return
    if isinstance(error, Exception):
        text = " ".join(str(error).split()) or type(error).__name__
        raise ConfigError(f"--ray-address: {cluster}: {text}") from None
    raise error
