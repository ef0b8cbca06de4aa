"""Service benchmark on the embedded default: `python scripts/bench_service.py [--json]`.

Starts what `make run` starts, in a temporary data directory: migrations, the shipped policies, one
Celery worker (prefork, concurrency 2, filesystem broker, SQLite) and uvicorn on a free port. After
a warm-up it measures, over real HTTP with httpx:
- latency, one design at a time: POST /designs until GET says succeeded (image excluded), and until
  the image is ready (image included), polled every 5 ms;
- sustained throughput: N designs submitted by C concurrent clients, designs/s from the first POST
  until the last one succeeded, and until the last image was ready.
Goals are drawn uniformly from the paper's box (0.1..0.5 m per axis) with a fixed seed.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import random
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import httpx

ROOT = Path(__file__).resolve().parents[1]
POLL_S = 0.005
LOAD_POLL_S = 0.2


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def goals(n: int, seed: int) -> list[list[float]]:
    rng = random.Random(seed)
    return [[round(rng.uniform(0.1, 0.5), 4) for _ in range(3)] for _ in range(n)]


def one(client: httpx.Client, goal: list[float]) -> dict[str, float | bool]:
    """Seconds from POST to succeeded and to image ready, for one design."""
    start = time.perf_counter()
    response = client.post("/designs", json={"goal": {"position": goal}})
    response.raise_for_status()
    location = response.headers["location"]
    done_s = None
    while True:
        body = client.get(location).json()
        now = time.perf_counter() - start
        if body["status"] in ("succeeded", "failed") and done_s is None:
            done_s = now
        if done_s is not None and body["image_status"] != "pending":
            return {"done_s": done_s, "image_s": now, "ok": body["status"] == "succeeded",
                    "reached": bool(body.get("reached")), "image_ok": body["image_status"] == "ready"}
        if now > 60:
            raise RuntimeError(f"design {location} stuck: {body}")
        time.sleep(POLL_S)


def group_cpu_s(pgid: int) -> float:
    """CPU seconds (user + system) used so far by the live processes of one process group."""
    ticks = os.sysconf("SC_CLK_TCK")
    total = 0.0
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:  # the process ended meanwhile
            continue
        if int(fields[2]) == pgid:  # fields[0] is the state; pgrp is the third field after the name
            total += (int(fields[11]) + int(fields[12])) / ticks
    return total


def throughput(base: str, goal_list: list[list[float]], concurrency: int,
               groups: dict[str, int] | None = None) -> dict[str, float]:
    """N designs posted by `concurrency` clients; rates from the first POST to the last finish.

    Each design's finish is the server's `finished_at`. The poller waits on one design at a time,
    oldest first (designs finish about in order), so it adds a few requests a second rather than
    becoming part of the load it measures; images are waited for the same way, afterwards.
    """
    groups = groups or {}
    cpu_before = {name: group_cpu_s(pgid) for name, pgid in groups.items()}
    client_before = time.process_time()
    with httpx.Client(base_url=base, timeout=30) as client:
        start, start_wall = time.perf_counter(), time.time()
        with ThreadPoolExecutor(concurrency) as pool:
            ids = list(pool.map(lambda g: client.post("/designs", json={"goal": {"position": g}}).json()["id"],
                                goal_list))
        posted_s = time.perf_counter() - start

        def wait_for(design_id: int, done: Any) -> dict[str, Any]:
            while True:
                body: dict[str, Any] = client.get(f"/designs/{design_id}").json()
                if done(body):
                    return body
                if time.perf_counter() - start > 600:
                    raise RuntimeError(f"design {design_id} unfinished after 600 s: {body}")
                time.sleep(LOAD_POLL_S)

        finished, reached = [], 0
        for design_id in sorted(ids):
            body = wait_for(design_id, lambda b: b["status"] in ("succeeded", "failed"))
            finished.append(dt.datetime.fromisoformat(body["finished_at"]).timestamp())
            reached += bool(body.get("reached"))
        for design_id in sorted(ids):
            wait_for(design_id, lambda b: b["image_status"] != "pending")
        image_at = time.perf_counter() - start
    n = len(goal_list)
    done_at = max(finished) - start_wall
    cpu = {f"cpu_ms_per_design_{name}": 1000 * (group_cpu_s(pgid) - cpu_before[name]) / n
           for name, pgid in groups.items()}
    cpu["cpu_ms_per_design_bench_client"] = 1000 * (time.process_time() - client_before) / n
    return {"designs": n, "concurrency": concurrency, "reached_under_load": reached, "posted_per_s": n / posted_s,
            "designs_per_s": n / done_at, "designs_with_image_per_s": n / image_at, "wall_s": image_at, **cpu}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--latency-samples", type=int, default=50)
    parser.add_argument("--designs", type=int, default=200)
    parser.add_argument("--concurrency", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    data_dir = Path(tempfile.mkdtemp(prefix="armforge-bench-"))
    env = {**os.environ, "DATA_DIR": str(data_dir)}
    py = sys.executable
    subprocess.run([py, "-m", "app.cli", "migrate"], cwd=ROOT, env=env, check=True, capture_output=True)
    subprocess.run([py, "-m", "worker.register_defaults"], cwd=ROOT, env=env, check=True, capture_output=True)
    port = free_port()
    logs = (data_dir / "worker.log").open("wb"), (data_dir / "api.log").open("wb")
    worker = subprocess.Popen([py, "-m", "celery", "-A", "worker.celery_app", "worker", "-Q", "designs,training",
                               "-c", "2", "--loglevel", "WARNING", "-n", "designs@%h"], cwd=ROOT, env=env,
                              stdout=logs[0], stderr=subprocess.STDOUT, start_new_session=True)
    renderer = subprocess.Popen([py, "-m", "celery", "-A", "worker.celery_app", "worker",
                                 "-Q", "renders",
                                 "-c", "1", "--loglevel", "WARNING", "-n", "renders@%h"], cwd=ROOT,
                                env={**env, "WORKER_NICE": "10"}, stdout=logs[0], stderr=subprocess.STDOUT,
                                start_new_session=True)
    api = subprocess.Popen([py, "-m", "uvicorn", "--factory", "app.main:create_app", "--port", str(port),
                            "--log-level", "warning"], cwd=ROOT, env=env, stdout=logs[1], stderr=subprocess.STDOUT,
                           start_new_session=True)
    base = f"http://127.0.0.1:{port}"
    try:
        with httpx.Client(base_url=base, timeout=30) as client:
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:
                try:
                    if client.get("/readyz").status_code == 200:
                        break
                except httpx.TransportError:
                    pass
                time.sleep(0.2)
            else:
                raise RuntimeError("service never became ready")
            for goal in goals(10, args.seed + 1):  # warm both pool children
                one(client, goal)
            samples = [one(client, g) for g in goals(args.latency_samples, args.seed)]
        done = sorted(s["done_s"] for s in samples)
        image = sorted(s["image_s"] for s in samples)
        load = throughput(base, goals(args.designs, args.seed + 2), args.concurrency,
                          {"api": api.pid, "design_worker": worker.pid, "render_worker": renderer.pid})
        result: dict[str, Any] = {
            "latency_samples": len(samples),
            "p50_ms_image_excluded": 1000 * statistics.median(done),
            "p95_ms_image_excluded": 1000 * done[int(0.95 * (len(done) - 1))],
            "p50_ms_with_image": 1000 * statistics.median(image),
            "p95_ms_with_image": 1000 * image[int(0.95 * (len(image) - 1))],
            "succeeded": sum(bool(s["ok"]) for s in samples), "reached": sum(bool(s["reached"]) for s in samples),
            "images_ready": sum(bool(s["image_ok"]) for s in samples), **load,
            "load_average": os.getloadavg()[0],
        }
    finally:
        for process in (api, worker, renderer):
            os.killpg(process.pid, signal.SIGTERM)
        for process in (api, worker, renderer):
            try:
                process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for key, value in result.items():
            print(f"{key:28s} {value:.1f}" if isinstance(value, float) else f"{key:28s} {value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
