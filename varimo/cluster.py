"""Where independent tasks run: in this process, or on a Dask cluster (``dask.distributed``).

Training fits one SLFM per unit and a bake writes shards of agents; each is a task that needs
nothing from the others. ``open_pool(spec)`` gives a ``Pool`` whose ``map`` runs such tasks and
yields their results as they finish:

- ``"none"``: one after another in this process (no Dask needed);
- ``"local"``: a ``LocalCluster`` of worker processes, one per core, started for the block and
  shut down after it (its dashboard address is printed);
- anything else: the address of a running Dask scheduler (``tcp://host:8786``).

``default_spec()`` is ``$VARIMO_SCHEDULER`` if set, else ``"local"`` when more than one core is
free and Dask is installed, else ``"none"``. Dask is the ``distributed`` extra; the runtime
never imports it. A task that raises is re-raised as a ``VarimoError`` naming the task's label
(a unit, a shard), so a user reads which piece failed and why, not a worker's traceback.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import sys
import uuid
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from varimo.runtime.errors import VarimoError

__all__ = ["ENV", "Pool", "default_spec", "open_pool"]

#: environment variable naming the default scheduler (``none``, ``local`` or an address)
ENV = "VARIMO_SCHEDULER"


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def default_spec() -> str:
    """``$VARIMO_SCHEDULER``, else ``"local"`` when Dask is installed and more than one core
    is free (cores minus the one-minute load average), else ``"none"``."""
    env = os.environ.get(ENV, "").strip()
    if env:
        return env
    if importlib.util.find_spec("distributed") is None:
        return "none"
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = 0.0
    return "local" if _cores() - load > 1.0 else "none"


class Pool:
    """Runs tasks ``fn(shared, item)`` for items, in this process (``client`` None) or on a
    Dask client. ``shared`` is sent to each worker once (scattered), not with every task."""

    def __init__(self, client: Any = None, workers: int = 1) -> None:
        self.client = client
        self.workers = workers

    @property
    def distributed(self) -> bool:
        return self.client is not None

    def map(self, fn: Callable[[Any, Any], Any], items: Iterable[Any], shared: Any = None,
            labels: Iterable[str] | None = None) -> Iterator[tuple[int, Any]]:
        """Yield ``(k, fn(shared, items[k]))`` as tasks finish (in order without Dask). A task
        that raises stops the map with a ``VarimoError`` naming ``labels[k]``; the tasks not
        yet finished are cancelled."""
        items = list(items)
        labels = list(labels) if labels is not None else [f"task {k}" for k in range(len(items))]
        if self.client is None:
            for k, item in enumerate(items):
                try:
                    yield k, fn(shared, item)
                except VarimoError as exc:
                    raise VarimoError(f"{labels[k]} failed: {exc}") from exc
                except Exception as exc:  # a fit or writer failing in numbers or I/O
                    raise VarimoError(f"{labels[k]} failed: {type(exc).__name__}: {exc}"
                                      ) from exc
            return
        from distributed import as_completed

        # a list of one, or a tuple would be scattered element by element (and None, which
        # there is nothing to send of, is passed as it is: Dask's scatter waits on it forever)
        data = None if shared is None else self.client.scatter([shared], broadcast=True)[0]
        run = uuid.uuid4().hex[:8]  # a fresh key per call: a rerun is not a cached result
        futures = [self.client.submit(fn, data, item, key=f"{fn.__name__}-{k}-{run}")
                   for k, item in enumerate(items)]
        index = {f.key: k for k, f in enumerate(futures)}
        try:
            for fut in as_completed(futures):
                k = index[fut.key]
                if fut.status == "error":
                    exc = fut.exception()
                    what = str(exc) if isinstance(exc, VarimoError) else (
                        f"{type(exc).__name__}: {exc}")
                    raise VarimoError(f"{labels[k]} failed: {what}")
                yield k, fut.result()
        finally:
            for f in futures:
                if not f.done():
                    f.cancel()

    def ordered(self, fn: Callable[[Any, Any], Any], items: Iterable[Any], shared: Any = None,
                labels: Iterable[str] | None = None,
                done: Callable[[int], None] | None = None) -> list[Any]:
        """``map``'s results in the order of ``items`` (so what is built from them does not
        depend on which worker finished first); ``done(k)`` after each task."""
        items = list(items)
        out: list[Any] = [None] * len(items)
        for k, result in self.map(fn, items, shared, labels):
            out[k] = result
            if done is not None:
                done(k)
        return out


@contextlib.contextmanager
def _without_env(name: str) -> Iterator[None]:
    old = os.environ.pop(name, None)
    try:
        yield
    finally:
        if old is not None:
            os.environ[name] = old


@contextlib.contextmanager
def open_pool(spec: str | None = None, workers: int | None = None, quiet: bool = False,
              timeout: str = "20s") -> Iterator[Pool]:
    """A ``Pool`` for ``spec`` (``none``, ``local`` or a scheduler address; None:
    ``default_spec()``) for the block. ``workers``: the local cluster's size (default one
    per core); ``timeout``: how long to wait for a scheduler at an address."""
    spec = (spec or default_spec()).strip()
    if spec == "none":
        yield Pool()
        return
    if workers is not None and workers < 1:
        raise VarimoError(f"--workers must be at least 1; got {workers}")
    if importlib.util.find_spec("distributed") is None:
        raise VarimoError(f"--scheduler {spec} needs Dask: pip install 'varimo[distributed]' "
                          "(or use --scheduler none)")
    from distributed import Client, LocalCluster

    if spec == "local":
        import dask

        n = workers or _cores()
        with contextlib.ExitStack() as stack:
            # Dask starts workers with MALLOC_TRIM_THRESHOLD_=65536, which turns off glibc's
            # adaptive mmap threshold: every NumPy temporary over 128 kB is then mapped and
            # unmapped anew, and the fits spend as long in page faults as in arithmetic
            stack.enter_context(dask.config.set(
                {"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}))
            # nor from this process's environment (another cluster's nanny may have put it
            # there: nannies update os.environ before they spawn)
            stack.enter_context(_without_env("MALLOC_TRIM_THRESHOLD_"))
            # one thread per worker: the fits and the sampler are NumPy-bound and keep their
            # BLAS at one thread, so processes, not threads, use the cores
            cluster = stack.enter_context(LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                silence_logs=40))
            client = stack.enter_context(Client(cluster))
            if not quiet:
                print(f"dask: local cluster of {n} worker(s); dashboard {client.dashboard_link}",
                      file=sys.stderr)
            yield Pool(client, n)
        return
    try:
        client = Client(spec, timeout=timeout)
    except (OSError, TimeoutError, ValueError) as exc:
        raise VarimoError(f"--scheduler {spec}: no Dask scheduler answers there ({exc}); "
                          "give 'local', 'none' or a running scheduler's address") from exc
    with client:
        n = len(client.scheduler_info().get("workers", {})) or 1
        if not quiet:
            print(f"dask: scheduler {spec} with {n} worker(s); dashboard "
                  f"{client.dashboard_link}", file=sys.stderr)
        yield Pool(client, n)
