"""Throwaway Redis and PostgreSQL 15 servers on 127.0.0.1, from the Debian packages that
scripts/system-deps.sh installs: the test fixtures (tests/conftest.py) and scripts/stack.py start them here."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

HOST = "127.0.0.1"
PG_BIN = Path("/usr/lib/postgresql/15/bin")


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as sock:
        sock.bind((HOST, 0))
        return int(sock.getsockname()[1])


def wait_for_port(port: int, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as sock:
            if sock.connect_ex((HOST, port)) == 0:
                return
        time.sleep(0.05)
    raise RuntimeError(f"nothing listened on port {port} within {timeout_s} s")


def start_redis(workdir: Path, port: int, *, new_session: bool = False) -> subprocess.Popen[bytes]:
    """redis-server on `port` without persistence (a restart loses every message), once it listens."""
    binary = shutil.which("redis-server")
    if binary is None:
        raise RuntimeError("redis-server is not installed (scripts/system-deps.sh installs it; make test runs it)")
    workdir.mkdir(parents=True, exist_ok=True)
    process = subprocess.Popen([binary, "--port", str(port), "--bind", HOST, "--save", "", "--appendonly", "no",
                                "--daemonize", "no", "--dir", str(workdir)], stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL, start_new_session=new_session)
    wait_for_port(port)
    return process


@dataclass
class PostgresCluster:
    """A running cluster: its port, data directory and the command prefix that runs as its owner."""

    port: int
    datadir: Path
    run_as: list[str]

    def pg(self, tool: str, *args: str, check: bool = True) -> None:
        """Run one of PostgreSQL's programs (pg_ctl, createdb...) as the cluster's owner."""
        subprocess.run([*self.run_as, str(PG_BIN / tool), *args], check=check, capture_output=True)

    def stop(self, mode: str = "fast") -> None:
        self.pg("pg_ctl", "-D", str(self.datadir), "-m", mode, "-w", "stop", check=False)


def start_postgres(base: Path, *, options: str = "") -> PostgresCluster:
    """A new cluster in `base` (superuser armforge, trust auth) listening on a free port.

    Run as root, the cluster belongs to the `postgres` user, which must reach its data directory.
    """
    if not (PG_BIN / "initdb").exists():
        raise RuntimeError(f"PostgreSQL 15 is not installed at {PG_BIN} (scripts/system-deps.sh installs it)")
    datadir, sockets = base / "data", base / "sockets"
    sockets.mkdir(parents=True)
    run_as: list[str] = []
    if os.geteuid() == 0:
        run_as = ["runuser", "-u", "postgres", "--"]
        for path in (base, sockets):
            shutil.chown(path, "postgres")
        base.chmod(0o755)
        for parent in base.parents:
            if parent == Path("/"):
                break
            parent.chmod(parent.stat().st_mode | 0o011)
    cluster = PostgresCluster(free_port(), datadir, run_as)
    cluster.pg("initdb", "-D", str(datadir), "-U", "armforge", "-A", "trust", "--no-sync", "-E", "UTF8")
    cluster.pg("pg_ctl", "-D", str(datadir), "-o", f"-p {cluster.port} -k {sockets} -c listen_addresses={HOST} "
               f"{options}", "-l", str(base / "postgres.log"), "-w", "-t", "60", "start")
    return cluster
