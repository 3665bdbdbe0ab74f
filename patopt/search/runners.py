"""How batches of evaluations run: serially, in local processes, or on a Dask cluster.

A runner has ``map(fn, arg_tuples) -> list`` (results in order) and ``close()``; ``fn``
must be a module-level function so it can be sent to other processes. Results never
depend on the runner: the work is split into the same deterministic batches.
"""

from __future__ import annotations

import importlib.util
import multiprocessing as mp
import socket
from concurrent.futures import ProcessPoolExecutor

from patopt.io.interrupt import ignore_sigint, sigint_ignored

__all__ = [
    "Runner",
    "SerialRunner",
    "ProcessRunner",
    "DaskRunner",
    "make_runner",
    "check_scheduler",
    "CONNECT_TIMEOUT",
]

#: Seconds to wait for a Dask scheduler before giving up (Dask's default is 30).
CONNECT_TIMEOUT = 5.0


class Runner:
    """The runner protocol: ``map(fn, arg_tuples) -> list`` in order, ``close()``, and a
    context manager that closes on exit (also on an interrupt)."""

    workers = 1

    def map(self, fn, arg_tuples):  # pragma: no cover - interface
        raise NotImplementedError

    def close(self):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


class SerialRunner(Runner):
    """Run every batch in this process."""

    def map(self, fn, arg_tuples):
        return [fn(*args) for args in arg_tuples]

    def close(self):
        pass


def _single_thread_numba():
    import numba

    ignore_sigint()  # Ctrl-C reaches the whole process group: the parent decides
    numba.set_num_threads(1)


class ProcessRunner(Runner):
    """``workers`` local processes (spawned, one numba thread each)."""

    def __init__(self, workers: int):

        self.workers = workers
        self.pool = ProcessPoolExecutor(
            workers, mp_context=mp.get_context("spawn"), initializer=_single_thread_numba
        )

    def map(self, fn, arg_tuples):
        return list(self.pool.map(fn, *zip(*arg_tuples))) if arg_tuples else []

    def close(self):
        self.pool.shutdown()


class DaskRunner(Runner):
    """A Dask cluster: ``"local"`` starts a ``LocalCluster`` of ``workers`` processes,
    anything else is a scheduler address such as ``tcp://host:8786`` (every worker must
    have patopt installed)."""

    def __init__(self, scheduler: str, workers: int = 2):
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise ValueError(
                "a Dask scheduler needs the dask extra: pip install 'patopt[dask]'"
            ) from None
        if scheduler == "local":
            with sigint_ignored():  # workers ignore Ctrl-C: the parent stops them
                self.cluster = LocalCluster(
                    n_workers=workers, threads_per_worker=1, dashboard_address=None, processes=True
                )
            self.client = Client(self.cluster)
        else:
            try:
                client = Client(scheduler, timeout=CONNECT_TIMEOUT)
            except (OSError, TimeoutError) as exc:
                raise ValueError(
                    f"scheduler: cannot reach the Dask scheduler {scheduler!r} within "
                    f"{CONNECT_TIMEOUT:g} s ({type(exc).__name__}); allowed: 'local' or the "
                    "address of a running scheduler"
                ) from None
            self.cluster, self.client = None, client

    def map(self, fn, arg_tuples):
        if not arg_tuples:
            return []
        futures = self.client.map(fn, *zip(*arg_tuples), pure=False)
        return self.client.gather(futures)

    def close(self):
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def make_runner(workers: int = 1, scheduler: str | None = None):
    """A Dask runner if ``scheduler`` is given, else processes if ``workers > 1``."""
    if scheduler:
        return DaskRunner(scheduler, workers)
    if workers > 1:
        return ProcessRunner(workers)
    return SerialRunner()


def check_scheduler(address, where: str = "scheduler") -> None:
    """Raise ``ValueError`` if a Dask scheduler cannot be used, before any work starts.

    ``"local"`` needs the dask extra; a ``tcp://host:port`` (or ``tls://``, or a bare
    ``host:port``) address must accept a connection within :data:`CONNECT_TIMEOUT`
    seconds (a quick socket probe, so an unreachable scheduler fails at once).
    """

    allowed = "allowed: 'local' or a reachable Dask scheduler address such as tcp://host:8786"
    if not isinstance(address, str) or not address.strip():
        raise ValueError(f"{where}: got {address!r}; {allowed}")
    if importlib.util.find_spec("distributed") is None:
        raise ValueError(
            f"{where}: got {address!r}, but Dask is not installed: pip install 'patopt[dask]'"
        )
    if address == "local":
        return
    scheme, sep, rest = address.partition("://")
    if not sep:
        scheme, rest = "tcp", address
    if scheme not in ("tcp", "tls"):
        return  # other transports (ucx, inproc, ...): Dask checks them when connecting
    host, colon, port = rest.rstrip("/").rpartition(":")
    host = host.strip("[]")
    if not colon or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"{where}: got {address!r}, not host:port; {allowed}")
    try:
        with socket.create_connection((host, int(port)), timeout=CONNECT_TIMEOUT):
            pass
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise ValueError(
            f"{where}: cannot reach the Dask scheduler at {address!r} ({reason}); {allowed}"
        ) from None
