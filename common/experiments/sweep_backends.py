"""``teleop-sweep``'s backends: the points on a pool of this machine's processes, or on Dask
distributed (a LocalCluster, or an existing cluster's scheduler).  Each calls ``on_row(i,
row)`` as a point finishes; on ``Interrupted`` (Ctrl-C, SIGTERM: ``interrupts``) the workers
are stopped, and they never see the Ctrl-C themselves."""

from __future__ import annotations

import json
import sys

from ..runtime.interrupts import children_ignore_interrupts, ignore_signals, worker_init


class GridError(Exception):
    pass


def _bar(total: int, quiet: bool):
    if quiet or not sys.stderr.isatty():
        return None
    from .progress import terminal_bar
    return terminal_bar(total, unit="point", desc="sweep")


def _done(i: int, n: int, pt: dict, row: dict, bar, log) -> None:
    if bar is not None:
        bar.update(1)
    else:
        log(f"[{i}/{n}] {json.dumps(pt)}: {row['error'] or 'ok'} ({row['wall_s']:.1f} s)")


def _indexed(job):
    task, shared, i, point = job
    return i, task(shared, point)


def run_local(task, shared, pts, todo, workers, quiet, log, on_row) -> None:
    """``task(shared, point)`` (``sweep.run_point``, which never raises) for the points
    ``todo`` (indices into ``pts``) on a pool of processes; ``on_row(i, row)``
    as each finishes.  The workers never see Ctrl-C (``interrupts``); on ``Interrupted`` they
    are terminated, the finished rows being logged already."""
    import multiprocessing
    bar = _bar(len(todo), quiet)
    with children_ignore_interrupts():
        pool = multiprocessing.get_context().Pool(workers, initializer=worker_init)
    try:
        tasks = [(task, shared, i, pts[i]) for i in todo]
        for k, (i, row) in enumerate(pool.imap_unordered(_indexed, tasks), 1):
            on_row(i, row)
            _done(k, len(todo), pts[i], row, bar, log)
        pool.close()
    except BaseException:
        ignore_signals()  # the cleanup is not cut short by a second Ctrl-C
        pool.terminate()
        raise
    finally:
        pool.join()
        if bar is not None:
            bar.close()


def run_dask(task, shared, pts, todo, workers, scheduler, quiet, log, on_row) -> None:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise GridError("--backend dask needs Dask distributed: pip install 'omni-teleop[sweep]' "
                        "(or pip install distributed)") from None
    cluster = client = None
    bar = None
    futs: list = []
    try:
        with children_ignore_interrupts(exec_children=True):  # the LocalCluster's workers: Ctrl-C is ours
            if scheduler:
                client = Client(scheduler, timeout="20s")
            else:
                cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                       dashboard_address=None)
                client = Client(cluster)
        log(f"dask: {len(client.scheduler_info()['workers'])} workers at {client.scheduler.address}")
        remote = client.scatter(shared, broadcast=True)
        futs = client.map(task, [remote] * len(todo), [pts[i] for i in todo], pure=False)
        index = {f.key: i for i, f in zip(todo, futs)}
        bar = _bar(len(todo), quiet)
        for k, fut in enumerate(as_completed(futs), 1):
            i = index[fut.key]
            try:
                row = fut.result()
            except Exception as exc:  # a worker lost with the point on it
                row = {"error": f"{type(exc).__name__}: {exc}"[:500], "wall_s": 0.0}
            on_row(i, row)
            _done(k, len(todo), pts[i], row, bar, log)
    except BaseException:
        ignore_signals()
        # the points still running are cancelled as the client leaves, and the cluster's comms
        # close under running tasks: each worker's, nanny's and scheduler's note of it is no news
        _quiet_worker()  # (a LocalCluster's nannies and scheduler log from this process)
        if client is not None and futs:
            try:
                client.run(_quiet_worker, wait=True)
            except Exception:
                pass
        raise
    finally:
        if bar is not None:
            bar.close()
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()


def _quiet_worker() -> None:
    import logging
    logging.getLogger("distributed").setLevel(logging.CRITICAL)
