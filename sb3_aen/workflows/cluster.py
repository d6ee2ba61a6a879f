"""Seeds as Ray tasks: ``sb3-aen seeds --ray [ADDRESS]`` and ``benchmarks/bench_learning.py --ray`` on a cluster.

:func:`~sb3_aen.workflows.seeds.run_seeds` plans (which seeds are new, interrupted or broken) and summarizes; with
``ray=`` each planned seed becomes one Ray task that runs the function a local worker process runs
(:func:`sb3_aen.workflows.seeds._worker`, one torch thread) on the same arguments, so its run folder holds what a
local run's holds. Tasks write straight into ``out_root``, which every node must see at the same path (NFS or
another shared file system); the driver reads the seed folders from there for the summary and its progress lines.

A seed that fails (an exception, a worker or node that died) is reported with its seed and traceback and the
others go on; it is not retried (``--resume`` restarts it, or continues it from its checkpoint). Ctrl-C (or
SIGTERM) on the driver asks every running seed to stop at a step boundary and save a resumable checkpoint, as
Ctrl-C does locally.

Ray is an optional dependency (``pip install -e ".[cluster]"``), imported only here and only when asked for.
See docs/cluster.md.
"""

from __future__ import annotations

import math
import os
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from sb3_aen.workflows.config import ConfigError
from sb3_aen.workflows.runs import EPISODES_CSV

INSTALL_HINT = 'pip install -e ".[cluster]"'

PROGRESS_EVERY_S = 60.0
"""How often the driver prints each unfinished seed's steps (from its ``episodes.csv`` in the shared folder)."""

INTERRUPT_GRACE_S = 300.0
"""After Ctrl-C, how long the driver waits for the stopped seeds to write their checkpoints (replay buffers)."""

_IN_FLIGHT: dict[Any, str] = {}  # ObjectRef -> "algo seed N", every seed task this driver still waits for
_LOCK = threading.Lock()


def import_ray() -> Any:
    """The ``ray`` module, or a :class:`ConfigError` saying how to install it."""
    try:
        import ray  # optional: ray (the cluster extra)
    except ImportError as exc:
        raise ConfigError(
            f"--ray needs Ray, which is not installed here ({exc}); install the cluster extra: {INSTALL_HINT}"
        ) from None
    return ray


def check_ray_cpus(num_cpus: float) -> float:
    if isinstance(num_cpus, bool) or not isinstance(num_cpus, (int, float)) or not (num_cpus > 0 and math.isfinite(num_cpus)):
        raise ConfigError(f"--ray-cpus must be a number of CPUs > 0, got {num_cpus!r}")
    return float(num_cpus)


@contextmanager
def ray_session(address: str | None = None) -> Iterator[Any]:
    """Connected to a Ray cluster while inside: ``address`` as ``ray.init`` takes it (``None``: Ray's own choice,
    i.e. ``RAY_ADDRESS``, else the cluster ``ray start`` runs on this machine, else a new local one). A driver that
    is already connected (``ray.init()`` called before, e.g. with a ``runtime_env``) is used as it is and stays
    connected; otherwise the connection is closed on the way out."""
    ray = import_ray()
    if ray.is_initialized():
        # an address the caller names is still checked: a driver connected elsewhere must not run the seeds on
        # its own cluster when --ray names another (that used to pass silently, on whatever Ray was connected to)
        check_reachable(address)
        _check_same_cluster(ray, address)
        yield ray
        return
    check_reachable(address)
    with _sigterm_kept():  # ray.init installs a SIGTERM handler of its own and leaves it after shutdown
        try:
            ray.init(address=address)
        except (ConnectionError, TimeoutError, RuntimeError, ValueError) as exc:
            text = str(exc).strip().splitlines()
            flag = f"--ray {address}" if address else "--ray"
            raise ConfigError(f"{flag}: cannot connect to a Ray cluster: {text[0] if text else type(exc).__name__}") from None
        try:
            yield ray
        finally:
            ray.shutdown()


#: Seconds to wait for a Ray head's port to answer before giving up (ray.init itself retries for minutes).
CONNECT_TIMEOUT_S = 10.0


def check_reachable(address: str | None, timeout: float = CONNECT_TIMEOUT_S) -> None:
    """For a ``host:port`` (or ``ray://host:port``) address, refuse at once (``ConfigError``, one line) when the host
    does not resolve or its port does not accept a connection within ``timeout`` s: ``ray.init`` would print retry
    lines for minutes instead. Other addresses (``auto``, ``local``, ``None``) are Ray's to resolve."""
    if not address or ":" not in address:
        return
    target = address.split("://", 1)[1] if "://" in address else address
    host, _, port_text = target.rpartition(":")
    try:
        port = int(port_text)
    except ValueError:
        raise ConfigError(f"--ray {address}: expected HOST:PORT (e.g. head:6379), got {address!r}") from None
    try:
        with socket.create_connection((host.strip("[]"), port), timeout=timeout):
            pass
    except socket.gaierror as exc:
        raise ConfigError(f"--ray {address}: cannot connect to a Ray cluster: host {host!r} does not resolve "
                          f"({exc.strerror or exc})") from None
    except OSError as exc:
        why = f"no answer within {timeout:g} s" if isinstance(exc, TimeoutError) else (exc.strerror or str(exc))
        raise ConfigError(f"--ray {address}: cannot connect to a Ray cluster: {host}:{port} {why} (is `ray start "
                          "--head` running there, and the port open?)") from None


def _check_same_cluster(ray: Any, address: str | None) -> None:
    """Refuse a ``host:port`` that is not the GCS address of the cluster this driver is already connected to
    (``ray://`` client addresses name a different port of the head and are not compared)."""
    if not address or ":" not in address or "://" in address:
        return
    connected = str(ray.get_runtime_context().gcs_address)

    def endpoint(text: str) -> tuple[str, str]:
        host, _, port = text.rpartition(":")
        try:
            return socket.gethostbyname(host.strip("[]")), port
        except OSError:
            return host, port

    if endpoint(address) != endpoint(connected):
        raise ConfigError(f"--ray {address}: this process is already connected to the Ray cluster at {connected}; "
                          "call ray.shutdown() first, or name that address")


@contextmanager
def _sigterm_kept() -> Iterator[None]:
    """Restore this process's SIGTERM handler on the way out."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.getsignal(signal.SIGTERM)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextmanager
def _sigterm_as_ctrl_c() -> Iterator[None]:
    """While inside (main thread), SIGTERM on the driver does what Ctrl-C does: the seeds save their checkpoints."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _seed_task(kwargs: dict[str, Any], mode: str, argv: list[str]) -> dict[str, Any]:
    """One seed on a Ray worker: the local path's worker function (:func:`sb3_aen.workflows.seeds._worker`)."""
    from sb3_aen.workflows.seeds import _worker  # cycle: seeds imports this module (for --ray)

    # a local worker (spawn) sees the driver's command line, and config.json records it: the same here
    sys.argv = list(argv)
    where = f"{socket.gethostname()} (pid {os.getpid()})"
    print(f"{kwargs['algo']} seed {kwargs['seed']}: {mode} on {where}", flush=True)
    return {**_worker(kwargs, mode), "node": where}


def _for_nodes(kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """The task's arguments with the driver's relative paths made absolute (a worker's working folder is its own)."""
    out = dict(kwargs)
    for key in ("out_dir", "hyperparams"):
        if out.get(key) and not os.path.isabs(out[key]):
            out[key] = os.path.abspath(out[key])
    return out


def steps_done(run_dir: str | os.PathLike) -> int | None:
    """The env steps of a run's last finished training episode (its ``episodes.csv``), ``None`` before the first."""
    path = Path(run_dir) / EPISODES_CSV
    try:
        with open(path, "rb") as fh:
            header = fh.readline().decode().strip().split(",")
            fh.seek(0, os.SEEK_END)
            fh.seek(max(0, fh.tell() - 4096))
            last = fh.read().decode(errors="replace").strip().splitlines()[-1].split(",")
        if last == header:
            return None
        return int(float(last[header.index("timesteps")]))
    except (OSError, ValueError, IndexError):
        return None


def _result(ray: Any, ref: Any, seed: int) -> dict[str, Any]:
    try:
        return ray.get(ref)
    except ray.exceptions.TaskCancelledError:
        return {"seed": seed, "ok": False, "error": "interrupted (cancelled before it started)"}
    except ray.exceptions.RayError as exc:  # the worker or its node died, the result was lost, ...
        text = str(exc).strip()
        first = text.splitlines()[0] if text else ""
        return {"seed": seed, "ok": False, "error": f"{type(exc).__name__}: {first}", "traceback": text}


def _check_fits(ray: Any, num_cpus: float) -> float:
    """The cluster's CPUs; refuse a task size no node has (Ray would queue it for ever)."""
    nodes = [n for n in ray.nodes() if n.get("Alive")]
    largest = max((float(n.get("Resources", {}).get("CPU", 0.0)) for n in nodes), default=0.0)
    if nodes and largest < num_cpus:
        raise ConfigError(
            f"--ray-cpus {num_cpus:g}: no node of the Ray cluster has that many CPUs (the largest has {largest:g})"
        )
    return float(ray.cluster_resources().get("CPU", 0.0))


def run_seed_tasks(
    algo: str,
    tasks: Mapping[int, dict[str, Any]],
    plan: Mapping[int, str],
    finished: Callable[[int, Mapping[str, Any]], None],
    write_summary: Callable[[], Any],
    *,
    num_cpus: float = 1.0,
    total_timesteps: int | None = None,
    verbose: int = 1,
) -> None:
    """Run each seed's ``tasks[seed]`` (``train_run`` arguments) as a Ray task in mode ``plan[seed]``; call
    ``finished(seed, result)`` on the driver as each one ends. Needs a connected driver (:func:`ray_session`).

    :param num_cpus: CPUs each task reserves (Ray runs as many at once as the cluster's CPUs allow).
    :param total_timesteps: each seed's budget, for the progress lines.
    """
    ray = import_ray()
    cpus = _check_fits(ray, check_ray_cpus(num_cpus))
    # A fresh worker process per seed (max_calls=1): seconds against hours of training, and nothing carries over
    # from one seed to the next, not even a module whose import a Ctrl-C (ray.cancel) cut short, which would break
    # every later seed on that worker.
    remote = ray.remote(max_calls=1)(_seed_task)
    argv = list(sys.argv)
    pending: dict[Any, int] = {}
    for seed, kwargs in tasks.items():
        # no automatic retry: a seed started again as "train" would find its own half-written folder;
        # --resume decides how to continue it (checkpoint, or a restart)
        ref = remote.options(num_cpus=num_cpus, max_retries=0, name=f"{algo}_seed{seed}").remote(
            _for_nodes(kwargs), plan[seed], argv
        )
        pending[ref] = seed
    with _LOCK:
        _IN_FLIGHT.update({ref: f"{algo} seed {seed}" for ref, seed in pending.items()})
    if verbose:
        print(
            f"ray: {len(pending)} {algo} seeds {sorted(pending.values())} submitted, {num_cpus:g} CPU each, "
            f"to a cluster of {cpus:g} CPUs",
            flush=True,
        )
    dirs = {seed: tasks[seed]["out_dir"] for seed in tasks}
    with _sigterm_as_ctrl_c():
        try:
            _wait(ray, pending, dirs, finished, algo, total_timesteps, verbose)
        except KeyboardInterrupt:
            if verbose:
                print(f"ray: interrupted; asking {len(pending)} {algo} seeds to save resumable checkpoints", file=sys.stderr)
            for ref in pending:
                ray.cancel(ref)  # a running task gets SIGINT: it stops at a step boundary and saves, as on Ctrl-C
            try:
                grace = time.monotonic() + INTERRUPT_GRACE_S
                _wait(ray, pending, dirs, finished, algo, total_timesteps, verbose, deadline=grace)
            except KeyboardInterrupt:  # a second Ctrl-C: stop waiting (--resume restarts seeds that did not save)
                pass
            write_summary()
            raise
        finally:
            with _LOCK:
                for ref in pending:
                    _IN_FLIGHT.pop(ref, None)


def _wait(
    ray: Any,
    pending: dict[Any, int],
    dirs: Mapping[int, str],
    finished: Callable[[int, Mapping[str, Any]], None],
    algo: str,
    total_timesteps: int | None,
    verbose: int,
    deadline: float | None = None,
) -> None:
    """Hand each result to ``finished`` as it comes; every :data:`PROGRESS_EVERY_S` print the others' steps."""
    next_progress = time.monotonic() + PROGRESS_EVERY_S
    while pending and (deadline is None or time.monotonic() < deadline):
        until = next_progress if deadline is None else min(next_progress, deadline)
        done, _ = ray.wait(list(pending), num_returns=1, timeout=max(0.0, until - time.monotonic()))
        for ref in done:
            seed = pending.pop(ref)
            with _LOCK:
                _IN_FLIGHT.pop(ref, None)
            result = _result(ray, ref, seed)
            if verbose and not result.get("ok") and result.get("traceback"):
                where = f" on {result['node']}" if result.get("node") else ""
                print(f"seed {seed}{where}: {result['traceback'].rstrip()}", file=sys.stderr)
            finished(seed, result)
        if verbose and pending and time.monotonic() >= next_progress:
            total = f"/{total_timesteps}" if total_timesteps else ""
            parts = []
            for seed in sorted(pending.values()):
                steps = steps_done(dirs[seed])
                parts.append(f"seed {seed} " + ("waiting" if steps is None else f"{steps}{total} steps"))
            print(f"ray: {algo}: " + ", ".join(parts), flush=True)
            next_progress = time.monotonic() + PROGRESS_EVERY_S


def cancel_all() -> list[str]:
    """Ask every seed task this driver still waits for to stop and save its checkpoint (what Ctrl-C does to one
    :func:`run_seed_tasks` call; for drivers that wait in several threads, such as ``bench_learning.py``). Their
    ``run_seeds`` calls then return. Returns what was cancelled (``"algo seed N"``)."""
    with _LOCK:
        refs = dict(_IN_FLIGHT)
    if refs:
        ray = import_ray()
        for ref in refs:
            ray.cancel(ref)
    return sorted(refs.values())


__all__ = ["INSTALL_HINT", "cancel_all", "import_ray", "ray_session", "run_seed_tasks", "steps_done"]
