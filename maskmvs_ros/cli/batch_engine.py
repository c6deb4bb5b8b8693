"""The Ray side of ``maskmvs batch``: one actor per worker, each replaying whole bags.

:func:`run_batch` starts a local Ray instance (or joins a cluster), creates
``workers`` :class:`BagWorker` actors (``threads`` CPUs each), hands each
idle actor the next bag and reports every finished bag to ``on_row`` as a
summary row (see :data:`ROW_FIELDS`). A worker loads the depth method and
weights once, in its constructor, and replays every bag it is given through
:func:`maskmvs_ros.cli.replay.replay`, the function ``maskmvs replay`` runs,
with a fresh :class:`~maskmvs_ros.stream.pipeline.DepthPipeline` (keyframes, pose
buffer) per bag around its one estimator, so a bag's outputs are the bytes
``maskmvs replay`` writes.

Failures: an error inside a bag (corrupt file, missing topic) is that bag's
row (status ``failed``, with the error); a worker process that dies (killed,
out of memory) is replaced by a new actor and its bag is retried once on
another worker, then recorded as failed.

Local mode stays on this machine: every Ray server binds to 127.0.0.1
(``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` makes Ray use the loopback address
as the node address; :func:`maskmvs_ros.cli.batch.local_ray_environment`
sets it before ``ray`` is imported), no dashboard, no usage stats, no metrics
export, and a small object store.
"""

from __future__ import annotations

import collections
import glob
import logging
import os
import re
import shutil
import signal
import socket
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import ray
from ray.exceptions import GetTimeoutError, RayActorError
from tqdm import tqdm

from maskmvs_ros.cli.batch import BagStatus, BagTask
from maskmvs_ros.cli.batch_progress import FrameProgress, ProgressSink
from maskmvs_ros.cli.replay import replay
from maskmvs_ros.core.estimator import DepthEstimator
from maskmvs_ros.core.metrics import METRIC_KEYS
from maskmvs_ros.errors import ConfigError
from maskmvs_ros.replay.harness import ReplayHarness, ReplayOptions
from maskmvs_ros.stream.params import NodeParams, validate_params
from maskmvs_ros.stream.pipeline import DepthPipeline, DropReason

__all__ = ["EngineConfig", "BagWorker", "run_batch", "OBJECT_STORE_BYTES", "MAX_ATTEMPTS"]

OBJECT_STORE_BYTES = 96 * 1024**2
"""Ray object store of a local instance (rows and progress counts are all that travel through it)."""
MAX_ATTEMPTS = 2
"""A bag whose worker dies is tried once more, on another worker."""
_POLL_S = 0.25


@dataclass(frozen=True)
class EngineConfig:
    """Where and how wide to run.

    Attributes:
        address: None starts a local Ray instance; ``auto``, ``HOST:PORT`` or
            ``ray://HOST:PORT`` joins a running cluster.
        workers: actors (None: the cluster's CPUs // ``threads``, or its GPUs).
        threads: CPUs (torch threads) per worker.
        gpu: give each worker one GPU.
        quiet: no progress bars, no worker logs.
    """

    address: str | None = None
    workers: int | None = None
    threads: int = 1
    gpu: bool = False
    quiet: bool = False


class BagWorker:
    """A Ray actor that holds one estimator and replays bags with it (see the module docstring)."""

    def __init__(self, param_values: dict[str, Any], options: ReplayOptions) -> None:
        self.params, self.options = validate_params(param_values), options
        self.ident = f"{socket.gethostname()}:{os.getpid()}"
        self.estimator, self.error = None, None
        try:
            self.estimator = DepthEstimator.from_config(self.params.estimator_config())
        except Exception as err:  # noqa: BLE001 - kept, and every bag given to this worker fails with it
            self.error = f"worker cannot load the model: {type(err).__name__}: {err}"

    def run(self, task: BagTask, attempt: int, sink: Any = None) -> dict[str, Any]:
        """Replay ``task`` (its outputs replaced); the summary row, never an exception."""
        start = time.perf_counter()
        if self.estimator is None:
            return task.row(BagStatus.FAILED, attempts=attempt, worker=self.ident, error=self.error)
        _remove_leftovers(task)
        try:
            harness = ReplayHarness(self.params, self.options, pipeline=DepthPipeline(self.params, self.estimator))
            progress = FrameProgress(sink, task.name) if sink is not None else None
            result, report = replay(
                harness,
                task.input,
                task.output,
                metrics_path=task.metrics,
                preview_dir=task.preview,
                preview_max=task.preview_max,
                quiet=True,
                progress=progress,
            )
        except Exception as err:  # noqa: BLE001 - any error is this bag's, recorded in its row
            return task.row(
                BagStatus.FAILED,
                attempts=attempt,
                worker=self.ident,
                wall_s=time.perf_counter() - start,
                error=f"{type(err).__name__}: {err}",
            )
        status = BagStatus.INTERRUPTED if result.interrupted else BagStatus.OK
        dropped = sum(result.drops.values())
        fields: dict[str, Any] = dict(
            attempts=attempt,
            worker=self.ident,
            frames_in=result.frames_in,
            frames_out=result.frames_out,
            dropped=dropped,
            wall_s=result.wall_s,
            frames_per_s=result.frames_in / max(result.wall_s, 1e-9),
            drops=report["dropped"],
            bad_messages=report["bad_messages"],
            **{f"dropped_{r.value}": result.drops.get(r, 0) for r in DropReason},
        )
        if task.metrics is not None:
            fields.update(frames_evaluated=report["frames_evaluated"], **{k: report.get(k) for k in METRIC_KEYS})
        return task.row(status, **fields)


def _remove_leftovers(task: BagTask) -> None:
    """What a killed earlier attempt left: partial bag folders, temporary metrics files, a half preview."""
    parent = task.output.parent
    leftovers = list(parent.glob(glob.escape(task.output.name) + ".partial*"))
    if task.metrics is not None:
        leftovers += task.metrics.parent.glob(glob.escape(task.metrics.name) + ".*.partial")
    if task.preview is not None and task.preview.is_dir():
        leftovers.append(task.preview)
    for path in leftovers:
        if path.is_dir():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)


def _connect(config: EngineConfig) -> int:
    """Start or join Ray; the number of workers to create."""
    common: dict[str, Any] = dict(
        include_dashboard=False, logging_level=logging.WARNING, log_to_driver=not config.quiet
    )
    if config.address is None:
        workers = config.workers or max(1, (os.cpu_count() or 1) // config.threads)
        ray.init(
            address="local",
            num_cpus=workers * config.threads,
            object_store_memory=OBJECT_STORE_BYTES,
            _system_config={
                "enable_worker_prestart": False,
                "prestart_worker_first_driver": False,
                "enable_metrics_collection": False,
            },
            **common,
        )
        node = ray.util.get_node_ip_address()
        if node != "127.0.0.1":
            raise ConfigError(
                f"local Ray instance came up on {node}, not 127.0.0.1 (ray was imported before "
                "local_ray_environment() ran)"
            )
    else:
        _check_reachable(config.address)
        try:
            ray.init(address=config.address, **common)
        except (ConnectionError, RuntimeError, ValueError) as err:
            raise ConfigError(f"--address {config.address!r}: cannot join the Ray cluster: {err}") from None
        resources = ray.cluster_resources()
        workers = config.workers or max(1, int(resources.get("CPU", 1) // config.threads))
    if config.gpu:
        gpus = int(ray.cluster_resources().get("GPU", 0))
        if gpus == 0:
            raise ConfigError("--device: a GPU was asked for, but the Ray cluster has no GPUs")
        workers = min(workers, gpus) if config.workers is None else workers
    return workers


def _check_reachable(address: str) -> None:
    """Refuse a HOST:PORT nobody listens on now (Ray itself would retry it for minutes)."""
    if address == "auto":
        return
    host, _, port = address.removeprefix("ray://").rpartition(":")
    try:
        socket.create_connection((host, int(port)), timeout=5).close()
    except OSError as err:
        raise ConfigError(
            f"--address {address!r}: no Ray cluster answers there ({err.strerror or err}); "
            "start one with `ray start --head`"
        ) from None


def run_batch(
    tasks: Sequence[BagTask],
    params: NodeParams,
    options: ReplayOptions,
    config: EngineConfig,
    on_start: Callable[[int], None],
    on_row: Callable[[dict[str, Any]], None],
) -> None:
    """Replay ``tasks`` on Ray: ``on_start(workers)`` once Ray is up, then ``on_row(row)`` per finished bag.

    Ray is shut down (local mode) or disconnected (cluster) on return, also
    on errors, Ctrl-C and SIGTERM (both raise KeyboardInterrupt). A cluster that
    cannot be joined raises ConfigError before ``on_start``.
    """
    previous = None
    try:
        workers = _connect(config)
        if threading.current_thread() is threading.main_thread():  # SIGTERM stops like Ctrl-C (Ray would abort)
            previous = signal.signal(signal.SIGTERM, _interrupt)
        on_start(workers)
        _schedule(tasks, params, options, config, workers, on_row)
    finally:
        ray.shutdown()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def _schedule(
    tasks: Sequence[BagTask],
    params: NodeParams,
    options: ReplayOptions,
    config: EngineConfig,
    workers: int,
    on_row: Callable[[dict[str, Any]], None],
) -> None:
    actor_class = ray.remote(BagWorker).options(
        num_cpus=config.threads, num_gpus=1 if config.gpu else 0, max_restarts=0, max_task_retries=0
    )
    params_ref, options_ref = ray.put(params.values), ray.put(options)
    idle = [actor_class.remote(params_ref, options_ref) for _ in range(min(workers, len(tasks)))]
    sink = None if config.quiet else ProgressSink.remote()  # type: ignore[attr-defined]  # a ray.remote class
    queue = collections.deque((task, 1) for task in tasks)
    running: dict[Any, tuple[Any, BagTask, int]] = {}
    bags = tqdm(total=len(tasks), unit="bag", desc="bags", disable=config.quiet, position=0)
    frames = tqdm(unit="frame", desc="frames", disable=config.quiet, position=1)
    try:
        while queue or running:
            while queue and idle:
                task, attempt = queue.popleft()
                actor = idle.pop(0)
                running[actor.run.remote(task, attempt, sink)] = (actor, task, attempt)  # type: ignore[attr-defined]
            ready, _ = ray.wait(list(running), num_returns=1, timeout=_POLL_S)
            for ref in ready:
                actor, task, attempt = running.pop(ref)
                try:
                    row = ray.get(ref)
                except RayActorError as err:
                    idle.append(actor_class.remote(params_ref, options_ref))  # a fresh worker in its place
                    if attempt < MAX_ATTEMPTS:
                        queue.appendleft((task, attempt + 1))  # the next idle worker is another one
                        continue
                    row = task.row(
                        BagStatus.FAILED, attempts=attempt, error=f"worker died {attempt} times: {_first_line(err)}"
                    )
                else:
                    idle.append(actor)
                on_row(row)
                bags.update(1)
            if sink is not None:
                _show_frames(frames, sink)
    finally:
        bags.close()
        frames.close()


def _first_line(err: BaseException) -> str:
    """The first line of a Ray error, without terminal colours."""
    text = re.sub(r"\x1b\[[0-9;]*m", "", str(err)).strip()
    return text.splitlines()[0] if text else type(err).__name__


def _show_frames(bar: Any, sink: Any) -> None:
    try:
        total, done = ray.get(sink.snapshot.remote(), timeout=_POLL_S)
    except GetTimeoutError:
        return
    bar.total = max(total, done)
    bar.n = done
    bar.refresh()
