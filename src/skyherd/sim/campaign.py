"""Campaigns of seeded trials on Dask: the machinery that ``skyherd stress`` and ``skyherd compare planning``
share.

A campaign is a list of trials, each a tuple of arguments to one picklable function, and each with a key
(a string that names the trial and everything its result depends on). ``run_trials`` runs them on a Dask
cluster (``dask_client``: one worker in this process, ``jobs`` worker processes on this machine, or the
cluster of a running scheduler) and returns the results in the plan's order, whatever order they finished
in. With a checkpoint file every finished trial is appended as one JSON line and trials already in it are
not run again, so an interrupted campaign resumes where it stopped.
"""

from __future__ import annotations

import hashlib
import json
import logging
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from functools import cache
from pathlib import Path
from typing import Any

from skyherd.errors import ConfigurationError
from skyherd.sim.scenario import Scenario, load_scenario


def package_version() -> str:
    """The installed skyherd's version (part of every checkpoint key)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("skyherd")
    except PackageNotFoundError:  # pragma: no cover - running from a source tree that was not installed
        from skyherd import __version__

        return __version__


def checkpoint_key(args: Sequence[Any], resolved: str, version: str, fields: int) -> str:
    """The identity of one planned trial in a checkpoint file: its arguments, a hash of its resolved
    scenario (``resolved``: every field after the trial's changes, as JSON), the package's ``version`` and
    the version of the result's ``fields``, so that a stored trial is never reused for a scenario file
    that changed, nor by another version of the code or of the result's fields."""
    digest = hashlib.sha256(resolved.encode()).hexdigest()[:16]
    return json.dumps({"trial": list(args), "scenario": digest, "version": version, "fields": fields})


def load_checkpoint(path: Path) -> dict[str, dict[str, Any]]:
    """Finished trials of an earlier, interrupted run: key -> result (a torn last line is ignored)."""
    done: dict[str, dict[str, Any]] = {}
    if not path.exists():
        return done
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as err:
        raise ConfigurationError(f"--checkpoint {path}: cannot be read ({err.strerror})") from None
    for line in text.splitlines():
        try:
            rec = json.loads(line)
            done[rec["key"]] = rec["result"]
        except (json.JSONDecodeError, KeyError, TypeError):
            continue
    return done


@contextmanager
def dask_client(jobs: int = 1, scheduler: str | None = None, connect_timeout: float = 10.0) -> Iterator[Any]:
    """A Dask client: of the cluster at ``scheduler`` (``tcp://HOST:PORT``), or of a cluster started here
    and closed on exit (one worker thread in this process for ``jobs = 1``, else ``jobs`` single-threaded
    worker processes on this machine)."""
    import distributed

    dask: Any = distributed  # untyped: called through Any

    if scheduler is not None:
        try:
            client = dask.Client(scheduler, timeout=f"{connect_timeout}s")
        except (OSError, TimeoutError) as err:
            raise ConfigurationError(f"--scheduler {scheduler}: no Dask scheduler answers ({err})") from None
        try:
            yield client
        finally:
            client.close()
        return
    where = {"host": "127.0.0.1"} if jobs > 1 else {}  # worker processes talk over loopback only
    try:
        cluster = dask.LocalCluster(
            n_workers=jobs,
            threads_per_worker=1,
            processes=jobs > 1,
            dashboard_address="127.0.0.1:0",  # its HTTP server on loopback, on a free port
            silence_logs=logging.ERROR,
            **where,
        )
    except RuntimeError as err:
        raise ConfigurationError(f"the local Dask cluster ({jobs} worker(s)) did not start: {err}") from None
    try:
        client = dask.Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


def run_trials(
    fn: Callable[..., dict[str, Any]],
    plan: Sequence[tuple[Any, ...]],
    keys: Sequence[str],
    *,
    prefix: str,
    progress: Callable[[int], None] | None = None,
    jobs: int = 1,
    checkpoint: Path | None = None,
    scheduler: str | None = None,
) -> list[dict[str, Any]]:
    """``fn(*args)`` for every ``args`` of ``plan`` on Dask, results in the plan's order.

    ``keys[i]`` names trial i in the checkpoint file (and, hashed, as the Dask task ``prefix-HASH``). A
    KeyboardInterrupt cancels the trials still queued and closes the cluster (no worker is left behind)
    before it propagates."""
    if len(keys) != len(plan):
        raise ValueError(f"{len(plan)} trials but {len(keys)} keys")
    done = load_checkpoint(checkpoint) if checkpoint is not None else {}
    results: list[dict[str, Any] | None] = [done.get(key) for key in keys]
    todo = [i for i, r in enumerate(results) if r is None]
    if progress is not None and len(todo) < len(plan):
        progress(len(plan) - len(todo))
    if not todo:
        return [r for r in results if r is not None]
    sink = checkpoint.open("a", encoding="utf-8") if checkpoint is not None else None

    def finish(i: int, result: dict[str, Any]) -> None:
        results[i] = result
        if sink is not None:
            sink.write(json.dumps({"key": keys[i], "result": result}) + "\n")
            sink.flush()
        if progress is not None:
            progress(1)

    try:
        import distributed

        as_completed: Any = distributed.as_completed
        with dask_client(jobs, scheduler) as client:
            futures = []
            index = {}
            for i in todo:
                key = f"{prefix}-" + hashlib.sha256(keys[i].encode()).hexdigest()[:24]
                fut = client.submit(fn, *plan[i], key=key, pure=False)
                futures.append(fut)
                index[fut.key] = i
            try:
                for fut in as_completed(futures):
                    finish(index[fut.key], fut.result())
            except BaseException:
                client.cancel(futures)
                raise
    finally:
        if sink is not None:
            sink.close()
    return [r for r in results if r is not None]


def trial_base(spec: str) -> Scenario:
    """A trial's scenario as loaded; parsed once per process and version of the file (a worker that
    outlives one campaign reads a scenario file again once it changed)."""
    path = Path(spec)
    stamp = (path.stat().st_mtime_ns, path.stat().st_size) if path.is_file() else None
    return _parsed(spec, stamp)


@cache
def _parsed(spec: str, stamp: tuple[int, int] | None) -> Scenario:
    return load_scenario(spec)
