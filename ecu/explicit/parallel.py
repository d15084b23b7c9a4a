"""Where the boxes of a synthesis are evaluated: this process, a local process pool, or Dask.

Each runner is a callable ``run_map(fn, argument_tuples, expand=None)`` that yields ``fn(*args)``
for every tuple, in completion order; with ``expand``, each result is first passed to
``expand(result)``, and the argument tuples it returns are started at once (a tree of work with
no barrier between its levels). The synthesis does not depend on the order (results are keyed by
the box's path in the tree), so the law is the same for any runner and any number of workers.
"""

from __future__ import annotations

import multiprocessing
import os
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any

Expand = Callable[[Any], Iterable[tuple]]
RunMap = Callable[[Callable[..., Any], list[tuple], Expand | None], Iterable[Any]]


def default_workers() -> int:
    """All local cores (the synthesis is CPU bound and the boxes are independent)."""
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)


def serial(fn: Callable[..., Any], args: list[tuple], expand: Expand | None = None) -> Iterator[Any]:
    """Evaluate in this process, first in first out (the synthesis's default runner)."""
    queue = deque(args)
    while queue:
        r = fn(*queue.popleft())
        if expand is not None:
            queue.extend(expand(r))
        yield r


class ProcessPool:
    """A pool of ``workers`` processes kept for the whole synthesis (each builds its OCP once)."""

    def __init__(self, workers: int) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers = workers
        # spawn: CasADi/IPOPT objects and BLAS threads are not fork-safe in general
        self._pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"))

    def __call__(
        self, fn: Callable[..., Any], args: list[tuple], expand: Expand | None = None
    ) -> Iterator[Any]:
        futures = {self._pool.submit(fn, *a) for a in args}
        while futures:
            done, futures = wait(futures, return_when=FIRST_COMPLETED)
            for f in done:
                r = f.result()
                if expand is not None:
                    futures |= {self._pool.submit(fn, *a) for a in expand(r)}
                yield r

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> ProcessPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class DaskRunner:
    """The same work on a Dask distributed cluster (``--scheduler ADDRESS``)."""

    def __init__(self, address: str) -> None:
        from distributed import Client

        try:
            self._client = Client(address, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise ConnectionError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
        self.workers = len(self._client.scheduler_info().get("workers", {}))

    def __call__(
        self, fn: Callable[..., Any], args: list[tuple], expand: Expand | None = None
    ) -> Iterator[Any]:
        from distributed import as_completed

        if not args:
            return
        running = as_completed([self._client.submit(fn, *a, pure=False) for a in args])
        for f in running:
            r = f.result()
            if expand is not None:
                for a in expand(r):
                    running.add(self._client.submit(fn, *a, pure=False))
            yield r

    def close(self) -> None:
        self._client.close()

    def __enter__(self) -> DaskRunner:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
