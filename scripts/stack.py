"""The stack `make run` starts, in a temporary directory on 127.0.0.1: scripts/load.py and
scripts/bench_service.py run against it.

`service` runs the migrations and registers the shipped policies, then starts what
scripts/serve.sh starts: a designs+training worker with 2 pool children, a renders worker with 1
child lowered with WORKER_NICE=10, and uvicorn (or several design workers, one of which
`Service.kill_design_worker` SIGKILLs and replaces). Without REDIS_URL and DATABASE_URL in `env` that is
the embedded default (SQLite, filesystem broker); `redis_server` and `postgres_server` start
throwaway servers for the production backend.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from scripts import localservers  # noqa: E402 (needs ROOT on the path)
from scripts.localservers import HOST, free_port  # noqa: E402


def stop(process: subprocess.Popen[bytes], timeout_s: float = 30) -> None:
    """SIGTERM the process group it leads, then SIGKILL it if it lingers."""
    if process.poll() is not None:
        return
    os.killpg(process.pid, signal.SIGTERM)
    try:
        process.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait(timeout=10)


@dataclass
class Server:
    """A running throwaway server: the URL to reach it and the process group its processes run in."""

    url: str
    pgid: int


@contextmanager
def redis_server(workdir: Path) -> Iterator[Server]:
    """A throwaway redis-server, in its own process group."""
    port = free_port()
    process = localservers.start_redis(workdir, port, new_session=True)
    try:
        yield Server(f"redis://{HOST}:{port}/0", process.pid)
    finally:
        stop(process)


@contextmanager
def postgres_server(base: Path) -> Iterator[Server]:
    """A throwaway PostgreSQL 15 cluster with one database, `armforge`.

    pg_ctl starts the postmaster in a new session, so its pid (postmaster.pid's first line) is the
    process group of the postmaster and of every backend it forks.
    """
    cluster = localservers.start_postgres(base, options="-c max_connections=200")
    try:
        cluster.pg("createdb", "-h", HOST, "-p", str(cluster.port), "-U", "armforge", "armforge")
        postmaster = int((cluster.datadir / "postmaster.pid").read_text().split()[0])
        yield Server(f"postgresql://armforge@{HOST}:{cluster.port}/armforge", os.getpgid(postmaster))
    finally:
        cluster.stop()


def process_stats() -> Iterator[tuple[int, list[str]]]:
    """Each live process's pid and the fields of its /proc/PID/stat after the command name: [0] the
    state, [1] the parent's pid, [2] the process group, ... [11] and [12] user and system CPU in ticks."""
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:  # the process ended meanwhile
            continue
        yield int(entry.name), fields


def group_pids(pgid: int) -> set[int]:
    """The live processes of one process group (a Celery worker and its pool children)."""
    return {pid for pid, fields in process_stats() if int(fields[2]) == pgid}


@dataclass
class Service:
    """A running stack: its base URL and its processes, each leading its own process group."""

    base: str
    api: subprocess.Popen[bytes]
    design_workers: list[subprocess.Popen[bytes]]
    render_worker: subprocess.Popen[bytes]
    design_command: list[str]
    popen_options: dict[str, Any]

    @property
    def design_worker(self) -> subprocess.Popen[bytes]:
        return self.design_workers[0]

    def groups(self) -> dict[str, int]:
        """Process-group ids by name (each process's pid), for CPU accounting."""
        workers = {("design_worker" if i == 0 else f"design_worker_{i + 1}"): w.pid
                   for i, w in enumerate(self.design_workers)}
        return {"api": self.api.pid, **workers, "render_worker": self.render_worker.pid}

    def kill_design_worker(self, index: int) -> set[int]:
        """SIGKILL design worker `index` with its pool children (no shutdown, no acknowledgement), start
        a fresh one in its place, and return the pids that were killed."""
        worker = self.design_workers[index]
        pids = group_pids(worker.pid)
        os.killpg(worker.pid, signal.SIGKILL)
        worker.wait(timeout=10)
        self.design_workers[index] = subprocess.Popen(
            [*self.design_command, "-n", f"designs{index + 1}-{time.monotonic_ns()}@%h"], **self.popen_options)
        return pids


@contextmanager
def service(env: dict[str, str], data_dir: Path, *, ready_timeout_s: float = 180, design_workers: int = 1,
            design_concurrency: int = 2) -> Iterator[Service]:
    """Migrations, shipped policies, the workers of scripts/serve.sh and uvicorn, once /readyz says 200.

    By default that is serve.sh's layout: one designs+training worker with 2 pool children. The load
    test asks for several design workers (`design_workers` of `design_concurrency` children each), so
    one can be killed while another keeps working.
    """
    py = sys.executable
    for module in ("app.cli", "worker.register_defaults"):
        args = [py, "-m", module] + (["migrate"] if module == "app.cli" else [])
        subprocess.run(args, cwd=ROOT, env=env, check=True, capture_output=True)
    port = free_port()
    log = (data_dir / "service.log").open("wb")
    common: dict[str, Any] = {"cwd": ROOT, "env": env, "stdout": log, "stderr": subprocess.STDOUT,
                              "start_new_session": True}
    celery = [py, "-m", "celery", "-A", "worker.celery_app", "worker", "--loglevel", "WARNING"]
    design_command = [*celery, "-Q", "designs,training", "-c", str(design_concurrency)]
    running = Service(
        base=f"http://{HOST}:{port}",
        design_workers=[subprocess.Popen([*design_command, "-n", f"designs{i + 1}@%h"], **common)
                        for i in range(design_workers)],
        render_worker=subprocess.Popen([*celery, "-Q", "renders", "-c", "1", "-n", "renders@%h"],
                                       **{**common, "env": {**env, "WORKER_NICE": "10"}}),  # as serve.sh lowers it
        api=subprocess.Popen([py, "-m", "uvicorn", "--factory", "app.main:create_app", "--host", HOST, "--port",
                              str(port), "--log-level", "warning"], **common),
        design_command=design_command, popen_options=common,
    )

    def processes() -> list[subprocess.Popen[bytes]]:
        return [*running.design_workers, running.render_worker, running.api]

    try:
        deadline = time.monotonic() + ready_timeout_s
        with httpx.Client(base_url=running.base, timeout=10) as client:
            while True:
                try:
                    if client.get("/readyz").status_code == 200:
                        break
                except httpx.TransportError:
                    pass
                if time.monotonic() > deadline or any(p.poll() is not None for p in processes()):
                    raise RuntimeError(f"service never became ready; see {data_dir / 'service.log'}")
                time.sleep(0.2)
        yield running
    finally:
        for process in reversed(processes()):
            stop(process)
