"""Shared fixtures: real redis-server and PostgreSQL servers on free localhost ports in temp dirs.

They install nothing (`make test` installs the Debian packages through scripts/system-deps.sh) and
start one server of each kind per test session, through scripts/localservers.py (which
scripts/load.py uses too). PostgreSQL refuses to run as root, so as root the cluster is initialised
and started as the `postgres` system user.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from scripts import localservers
from scripts.localservers import free_port, wait_for_port

__all__ = ["free_port", "wait_for_port"]  # imported from here by the tests


@dataclass
class RedisServer:
    port: int
    process: subprocess.Popen[bytes]
    workdir: Path

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/0"

    def flush(self) -> None:
        import redis

        redis.Redis(port=self.port).flushall()


def start_redis(workdir: Path, port: int | None = None) -> RedisServer:
    port = port or free_port()
    return RedisServer(port, localservers.start_redis(workdir, port), workdir)


@pytest.fixture(scope="session")
def redis_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[RedisServer]:
    server = start_redis(tmp_path_factory.mktemp("redis"))
    yield server
    server.process.terminate()
    server.process.wait(timeout=10)


class PostgresServer(localservers.PostgresCluster):
    def url(self, database: str = "postgres") -> str:
        return f"postgresql+psycopg://armforge@127.0.0.1:{self.port}/{database}"

    def create_database(self, prefix: str = "t") -> str:
        """A fresh, empty database; returns its SQLAlchemy URL."""
        import psycopg

        name = f"{prefix}_{uuid.uuid4().hex[:10]}"
        with psycopg.connect(f"host=127.0.0.1 port={self.port} user=armforge dbname=postgres",
                             autocommit=True) as conn:
            conn.execute(f'CREATE DATABASE "{name}"')
        return self.url(name)


@pytest.fixture(scope="session")
def postgres_server() -> Iterator[PostgresServer]:
    # No durability needed: the cluster is thrown away with the session. Its folder is not under pytest's
    # basetemp: run as root, the cluster belongs to the `postgres` user, and every pytest session that starts
    # (another one beside this, say) resets /tmp/pytest-of-root to 0700, which locks that user out mid-run.
    base = Path(tempfile.mkdtemp(prefix="armforge-test-postgres-"))
    try:
        cluster = localservers.start_postgres(base / "cluster", options="-c fsync=off -c full_page_writes=off")
        server = PostgresServer(cluster.port, cluster.datadir, cluster.run_as)
        yield server
        server.stop("immediate")
    finally:
        shutil.rmtree(base, ignore_errors=True)


@pytest.fixture(scope="session")
def tiny_policy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real DQN policy artifact from a 20-episode training run (about a second)."""
    from armforge.rl.training import train

    out = tmp_path_factory.mktemp("tiny-policy")
    result = train("dqn", catalog="hebi-x", episodes=20, seed=0, out_dir=out)
    return result.policy_path
