"""Where frames run in parallel: a process pool that survives a dead worker, or dask.

The pool keeps at most ``jobs`` frames in flight. When a worker process dies (killed, out
of memory, a crash in native code) the pool breaks and every frame in it with it: the pool
is rebuilt, and each frame that was in flight runs again alone in a fresh one-worker pool,
so only the frame that kills its worker fails (a worker killed from outside just costs its
frame a rerun). dask.distributed retries lost workers' tasks itself (``KilledWorker``
fails that frame alone).

Security: a ``local:N`` cluster listens on 127.0.0.1 only, with the dashboard off unless
asked for (then on 127.0.0.1 too) and the scheduler's HTTP pages cut to ``/health`` (and
``/sitemap.json``). Any local user can still connect to the scheduler and run code in its
workers: use it on machines whose users you trust (docs/reliability.md).
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import socket
import sys
import time
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context

from photoelastic import schema
from photoelastic.pipeline.config import Config, ConfigError
from photoelastic.pipeline.frame import FrameNameFilter, FrameResult, process_frame, summary_row

log = logging.getLogger(__name__)

#: seconds to reach a remote scheduler before the run is refused
CONNECT_TIMEOUT = 5.0

_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS")


def log_setup() -> tuple[int, str | None]:
    """The parent's root log level and format, for workers (a spawned process starts with
    no handlers, so its frame warnings would be lost)."""
    root = logging.getLogger()
    fmt = next((h.formatter._fmt for h in root.handlers if h.formatter is not None), None)
    return root.getEffectiveLevel(), fmt


#: the pool worker's parent (the run), set by _worker_init; None outside pool workers
_PARENT: list[int] = []


def _watch_parent(ppid: int) -> None:
    # a worker whose run was killed (SIGTERM, SIGKILL) must not live on holding memory
    while True:
        time.sleep(1.0)
        if os.getppid() != ppid:
            os._exit(1)


def _orphaned() -> bool:
    return bool(_PARENT) and os.getppid() != _PARENT[0]


def _worker_init(log_setup: tuple[int, str | None] | None = None,
                 ppid: int | None = None) -> None:
    import cv2
    cv2.setNumThreads(1)
    for var in _THREAD_VARS:
        os.environ[var] = "1"
    if log_setup is not None and not logging.getLogger().handlers:
        level, fmt = log_setup
        if fmt:
            logging.basicConfig(level=level, stream=sys.stderr, format=fmt)
        else:
            logging.basicConfig(level=level, stream=sys.stderr)
        for h in logging.getLogger().handlers:
            h.addFilter(FrameNameFilter())
    if ppid is not None and ppid != os.getpid():
        import threading
        _PARENT[:] = [ppid]
        if _orphaned():     # the run died while this worker was starting
            os._exit(1)
        threading.Thread(target=_watch_parent, args=(ppid,), daemon=True).start()


@contextlib.contextmanager
def single_threaded_env() -> Iterator[None]:
    """Children inherit one-thread BLAS/OpenMP settings (set before they import numpy)."""
    old = {v: os.environ.get(v) for v in _THREAD_VARS}
    os.environ.update({v: "1" for v in _THREAD_VARS})
    try:
        yield
    finally:
        for v, val in old.items():
            if val is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = val





def check_scheduler(scheduler: str) -> tuple[str, int | str]:
    """``("local", n_workers)`` or ``("remote", address)`` for a ``--scheduler`` value;
    ConfigError naming ``--scheduler`` for anything else (before any work)."""
    text = scheduler.strip()
    m = re.fullmatch(r"local(?::(-?\d+))?", text)
    if m:
        if m.group(1) is None:
            return "local", 0
        n = int(m.group(1))
        if n < 1:
            raise ConfigError(f"--scheduler: {scheduler!r}: a local cluster needs at least 1 "
                              f"worker (local:N with N >= 1)")
        return "local", n
    m = re.fullmatch(r"(?:(tcp|tls)://)?([A-Za-z0-9_.\-]+|\[[0-9A-Fa-f:.]+\]):(\d{1,5})", text)
    if not m or not 1 <= int(m.group(3)) <= 65535:
        raise ConfigError(f"--scheduler: {scheduler!r} is not a scheduler address (expected "
                          f"tcp://host:port, tls://host:port or local:N)")
    return "remote", text if m.group(1) else f"tcp://{text}"


def check_reachable(address: str, timeout: float = CONNECT_TIMEOUT) -> None:
    """Refuse (ConfigError naming ``--scheduler``) a scheduler that does not answer a TCP
    connection within ``timeout`` seconds (dask's own wait is 30 s)."""
    host, port = address.split("://", 1)[1].rsplit(":", 1)
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout):
            pass
    except OSError as exc:
        raise ConfigError(f"--scheduler: cannot reach {address} within {timeout:g} s "
                          f"({exc.strerror or type(exc).__name__})") from None


def _work(ref, cfg: Config, out_dir: str, key: str, owner: dict | None = None,
          log_setup: tuple[int, str | None] | None = None) -> FrameResult:
    _worker_init(log_setup)
    if _orphaned():         # a frame queued before the run was killed: not started
        os._exit(1)
    return process_frame(ref, cfg, out_dir, key=key, owner=owner)


def _failed(ref, exc: BaseException) -> FrameResult:
    if isinstance(exc, BrokenProcessPool):
        msg = "the worker process died on this frame (killed, out of memory or a crash)"
    else:
        msg = " ".join(str(exc).split()) or type(exc).__name__
    log.warning("frame %s failed: worker: %s", ref.name, msg)
    return FrameResult(row=summary_row(ref, None, schema.STATUS_FAILED, f"worker: {msg}", 0.0))


def _new_pool(jobs: int) -> ProcessPoolExecutor:
    return ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn"),
                               initializer=_worker_init, initargs=(log_setup(), os.getpid()))


Finish = Callable[[object, FrameResult], None]


def _alone(item: tuple, cfg: Config, out: str, owner: dict | None) -> FrameResult:
    """A frame that was in flight when its pool broke, run again in a pool of its own."""
    ref, key = item
    pool = _new_pool(1)
    try:
        return pool.submit(_work, ref, cfg, out, key, owner).result()
    except Exception as exc:   # the worker died again under this frame: it fails alone
        return _failed(ref, exc)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def run_pool(pending: list[tuple], cfg: Config, out: str, jobs: int, finish: Finish,
             owner: dict | None = None) -> None:
    """Run ``pending`` (ref, key) frames on a pool of ``jobs`` processes; ``finish(ref,
    result)`` as each ends. A dead worker fails its frame alone (module docstring).
    ``owner``: the output lock's record, checked by each frame before it is put in place."""
    queue = deque(pending)
    pool = _new_pool(jobs)
    inflight: dict = {}
    try:
        while queue or inflight:
            while queue and len(inflight) < jobs:
                item = queue.popleft()
                inflight[pool.submit(_work, item[0], cfg, out, item[1], owner)] = item
            done, _ = wait(list(inflight), return_when=FIRST_COMPLETED)
            if not any(isinstance(f.exception(), BrokenProcessPool) for f in done):
                for fut in done:
                    item = inflight.pop(fut)
                    exc = fut.exception()
                    finish(item[0], _failed(item[0], exc) if exc else fut.result())
                continue
            # the pool is broken: every frame in it ends at once, finished or not
            wait(list(inflight))
            suspects = []
            for fut, item in inflight.items():
                exc = fut.exception()
                if isinstance(exc, BrokenProcessPool):
                    suspects.append(item)
                else:
                    finish(item[0], _failed(item[0], exc) if exc else fut.result())
            inflight.clear()
            pool.shutdown(wait=True, cancel_futures=True)
            log.warning("a worker process died: the pool is rebuilt and the %d frame(s) it "
                        "was running are run again one at a time", len(suspects))
            for item in suspects:
                finish(item[0], _alone(item, cfg, out, owner))
            pool = _new_pool(jobs)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def dask_executor(kind: str, where: int | str, jobs: int, *, dashboard: bool = False):
    """(submit, iterate-completed futures, close) on dask.distributed: a local cluster
    (``kind`` "local", ``where`` workers, 0 for ``jobs``) or the scheduler at ``where``."""
    # importing distributed applies its own logging config ("distributed": INFO) over
    # the level the caller gave it (the CLI's -q printed ~24 cluster INFO lines)
    dlog = logging.getLogger("distributed")
    before = dlog.level
    try:
        import dask
        from dask.distributed import Client, LocalCluster
        from dask.distributed import as_completed as dask_completed
    except ImportError as exc:
        raise ConfigError("--scheduler needs dask.distributed "
                          "(pip install 'photoelastic[dask]')") from exc
    finally:
        if before != logging.NOTSET:
            dlog.setLevel(before)
    cluster = None
    if kind == "local":
        # without the dashboard its info pages (workers, logs, call stacks) go too;
        # /health stays for the nannies
        quiet = {"distributed.scheduler.http.routes": ["distributed.http.health"],
                 "distributed.worker.http.routes": ["distributed.http.health"],
                 # the workers' statistical profiler (for the dashboard) samples every 10 ms
                 # and keeps what it saw: over 120 small frames it grew the two workers by
                 # 47 MB and cost 20 % more CPU per frame (docs/speed.md)
                 "distributed.worker.profile.enabled": False}
        with dask.config.set({} if dashboard else quiet):
            # the scheduler's HTTP server (its /health for the nannies) runs without the
            # dashboard too, by default on port 8787: on a free localhost port instead, so
            # two runs on one machine do not collide
            cluster = LocalCluster(n_workers=int(where) or jobs, threads_per_worker=1,
                                   processes=True, host="127.0.0.1",
                                   dashboard_address="127.0.0.1:0" if dashboard else None,
                                   scheduler_kwargs=None if dashboard else {
                                       "dashboard": False, "dashboard_address": "127.0.0.1:0"})
        if dashboard:
            log.info("dask dashboard (this machine only): %s", cluster.dashboard_link)
        client = Client(cluster)
    else:
        try:
            client = Client(str(where), timeout=CONNECT_TIMEOUT)
        except (OSError, TimeoutError) as exc:
            raise ConfigError(f"--scheduler: cannot connect to {where}: "
                              f"{' '.join(str(exc).split())}") from None

    def close() -> None:
        client.close()
        if cluster is not None:
            cluster.close()

    return (lambda *a: client.submit(_work, *a, log_setup(), pure=False),
            dask_completed, close)
