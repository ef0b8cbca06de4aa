"""A live armforge (scripts/serve.sh: migrations, shipped policies, real Celery workers, uvicorn) on a
temporary SQLite database, and headless Debian Chromium driven by Playwright. Screenshots go to
test-artifacts/e2e/ (git-ignored)."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from scripts.localservers import free_port

ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]
API_KEY = "e2e-test-key-0123456789abcdef"
SHOTS = ROOT / "test-artifacts" / "e2e"
START_TIMEOUT_S = 120.0
SERVER_LOG: list[Path] = []
"""The live server's log (serve.sh and its workers), for failure messages."""


def server_trouble() -> str:
    """The worker's fatal lines from the live server's log, or '' (for assertion messages)."""
    if not SERVER_LOG or not SERVER_LOG[0].exists():
        return ""
    text = SERVER_LOG[0].read_text(errors="replace")
    lines = [ln for ln in text.splitlines() if "CRITICAL" in ln or "Unrecoverable" in ln]
    return ("; server log: " + " | ".join(lines[-3:])) if lines else ""


def wait_done(page: Any, design_id: int, *, timeout_s: float) -> dict[str, Any]:
    """Poll a design (through the page's request context) until it is final and its picture is no longer
    pending; fails naming the design, the wait and the worker's fatal log lines after `timeout_s`."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        design: dict[str, Any] = page.request.get(f"/designs/{design_id}").json()
        if design["status"] in ("succeeded", "failed") and design["image_status"] != "pending":
            return design
        time.sleep(0.3)
    raise AssertionError(f"design {design_id} did not finish in {timeout_s:.0f} s{server_trouble()}")


def _ready(base: str) -> dict[str, Any] | None:
    try:
        with urllib.request.urlopen(f"{base}/readyz", timeout=2) as response:
            body: dict[str, Any] = json.loads(response.read())
            return body
    except Exception:  # noqa: BLE001 - not up yet
        return None


@pytest.fixture(scope="session")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    if not Path(CHROMIUM).exists():
        pytest.fail(f"{CHROMIUM} is missing: install Debian's chromium package")
    data = tmp_path_factory.mktemp("armforge-e2e")
    port = free_port()
    env = dict(os.environ, DATA_DIR=str(data), PORT=str(port), HOST="127.0.0.1", API_KEY=API_KEY,
               WORKER_CONCURRENCY="1", LOG_LEVEL="WARNING", PY=str(ROOT / ".venv" / "bin" / "python"))
    SERVER_LOG[:] = [data / "serve.log"]
    log = (data / "serve.log").open("w")
    proc = subprocess.Popen(["bash", "scripts/serve.sh"], cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while True:
            body = _ready(base)
            if body and body.get("ready"):
                break
            if proc.poll() is not None or time.monotonic() > deadline:
                log.flush()
                tail = (data / "serve.log").read_text()[-3000:]
                pytest.fail(f"armforge did not become ready ({body}); log tail:\n{tail}")
            time.sleep(0.5)
        yield base
    finally:
        # serve.sh runs uvicorn in its own group and each Celery worker in a session of its own; on
        # TERM its trap stops the workers. Whatever is still alive after that is killed by its id.
        found = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True, check=False)
        groups = [proc.pid, *(int(pid) for pid in found.stdout.split())]
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=30)
        for group in groups:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(group, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=5)
        log.close()


@pytest.fixture(scope="session")
def browser() -> Iterator[Any]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        chromium = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield chromium
        chromium.close()


@pytest.fixture
def page(browser: Any, server: str, request: pytest.FixtureRequest) -> Iterator[Any]:
    context = browser.new_context(viewport={"width": 1280, "height": 900}, base_url=server)
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    yield page
    SHOTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(SHOTS / f"{request.node.name}.png"), full_page=True)
    context.close()
    assert not errors, f"JavaScript errors on the page: {errors}"
