"""How batches of evaluations run: serially, in local processes, or on a Dask cluster.

A runner has ``map(fn, arg_tuples) -> list`` (results in order) and ``close()``; ``fn``
must be a module-level function so it can be sent to other processes. Results never
depend on the runner: the work is split into the same deterministic batches.
"""

from __future__ import annotations

__all__ = ["Runner", "SerialRunner", "ProcessRunner", "DaskRunner", "make_runner"]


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

    from .interrupt import ignore_sigint

    ignore_sigint()  # Ctrl-C reaches the whole process group: the parent decides
    numba.set_num_threads(1)


class ProcessRunner(Runner):
    """``workers`` local processes (spawned, one numba thread each)."""

    def __init__(self, workers: int):
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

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
            from .interrupt import sigint_ignored

            with sigint_ignored():  # workers ignore Ctrl-C: the parent stops them
                self.cluster = LocalCluster(
                    n_workers=workers, threads_per_worker=1, dashboard_address=None, processes=True
                )
            self.client = Client(self.cluster)
        else:
            self.cluster, self.client = None, Client(scheduler)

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
