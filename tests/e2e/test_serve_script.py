"""`make run` (scripts/serve.sh) stops everything it started when the script alone is sent TERM."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from scripts.localservers import free_port
from tests.e2e.conftest import API_KEY, ROOT, START_TIMEOUT_S, _ready


def descendants(pid: int) -> set[int]:
    found = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True, check=False).stdout.split()
    children = {int(child) for child in found}
    return children.union(*(descendants(child) for child in children))


def command_line(pid: int) -> bytes | None:
    """The process's command line, or None when it has already exited (a short-lived child seen by pgrep)."""
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ")
    except OSError:
        return None


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_term_to_the_script_stops_the_api_and_both_workers(tmp_path: Path) -> None:
    port = free_port()
    env = dict(os.environ, DATA_DIR=str(tmp_path / "var"), PORT=str(port), HOST="127.0.0.1", API_KEY=API_KEY,
               WORKER_CONCURRENCY="1", LOG_LEVEL="WARNING", PY=str(ROOT / ".venv" / "bin" / "python"))
    log = (tmp_path / "serve.log").open("w")
    proc = subprocess.Popen(["bash", "scripts/serve.sh"], cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)
    started: set[int] = set()
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while _ready(f"http://127.0.0.1:{port}") is None:
            if proc.poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"serve.sh did not come up: {(tmp_path / 'serve.log').read_text()[-2000:]}")
            time.sleep(0.5)
        lines = {pid: command_line(pid) for pid in descendants(proc.pid)}
        started = {pid for pid, line in lines.items() if line is not None}
        commands = [line for line in lines.values() if line is not None]
        assert sum(b"uvicorn" in c for c in commands) == 1 and sum(b"celery" in c for c in commands) >= 2
        os.kill(proc.pid, signal.SIGTERM)  # the script only, as `kill PID` would
        proc.wait(timeout=60)
        deadline = time.monotonic() + 30
        while any(alive(pid) for pid in started) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not [pid for pid in started if alive(pid)], "processes serve.sh started outlived it"
    finally:
        for pid in (proc.pid, *started):
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, signal.SIGKILL)
        log.close()
