"""Parallel runs shared by the Monte Carlo and the speed sweep: a pool of spawned processes that
is stopped whole on an error or Ctrl-C, and the connection to a dask.distributed scheduler."""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp

from camless.errors import InputError


def process_pool(workers: int) -> cf.ProcessPoolExecutor:
    """A pool of ``workers`` spawned processes (no fork: CasADi and threads do not survive it)."""
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"))


def stop_pool(ex: cf.ProcessPoolExecutor) -> None:
    """Cancel what is queued and terminate the pool's own children (an error or Ctrl-C)."""
    procs = list(getattr(ex, "_processes", {}).values())
    ex.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()


def dask_client(scheduler: str):
    """A dask.distributed Client of the scheduler at ``scheduler``; InputError if dask is missing
    or the scheduler does not answer."""
    try:
        from distributed import Client
    except ImportError:
        raise InputError("--scheduler needs dask.distributed", "--scheduler",
                         "pip install 'camless[dask]'") from None
    try:
        return Client(scheduler, timeout="20s")
    except (OSError, TimeoutError) as exc:
        raise InputError(f"cannot connect to the dask scheduler ({exc})", "--scheduler",
                         "give the scheduler's address, e.g. tcp://127.0.0.1:8786") from None
