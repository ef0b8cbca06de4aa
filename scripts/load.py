"""Bounded load test: `python scripts/load.py --backend embedded|production [--designs 500 --concurrency 50]`.

Starts its own stack in a temporary directory, on 127.0.0.1 only, exactly as `make run` lays it out
(migrations, the shipped policies, a designs+training worker with 2 children, a renders worker with
1 child, uvicorn), on either
- `embedded`: SQLite (WAL) and kombu's filesystem broker, or
- `production`: a redis-server and a PostgreSQL 15 cluster started here from the Debian binaries.
Then C client threads (httpx) each submit a design, poll its Location every 200 ms until it is
final, and submit the next, until N designs were submitted (a closed loop: C designs in flight).

It reports throughput (designs/s from the first POST to the last final status), POST latency and
end-to-end latency (POST sent -> `succeeded` seen, image excluded) p50/p95, and checks from the
database that every submitted design exists once, finished, and was run by exactly one delivery
(attempts == 1): none lost, none duplicated. It stops by itself: everything it started is stopped
at the end, and the run gives up after --max-s seconds. Exit status 1 when a check fails.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import statistics
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from contextlib import ExitStack
from dataclasses import asdict, dataclass, field
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from scripts.stack import postgres_server, redis_server, service  # noqa: E402 (needs ROOT on the path)

POLL_S = 0.2


@dataclass
class Outcome:
    id: int
    post_s: float
    done_s: float
    status: str


@dataclass
class Report:
    backend: str
    designs: int
    concurrency: int
    wall_s: float = 0.0
    designs_per_s: float = 0.0
    post_p50_ms: float = 0.0
    post_p95_ms: float = 0.0
    done_p50_ms: float = 0.0
    done_p95_ms: float = 0.0
    succeeded: int = 0
    failed: int = 0
    http_errors: int = 0
    rows_in_database: int = 0
    rows_unfinished: int = 0
    rows_run_more_than_once: int = 0
    distinct_ids: int = 0
    images_ready_at_end: int = 0
    queue_wait_p50_ms: float = 0.0
    run_p50_ms: float = 0.0
    load_average: float = 0.0
    problems: list[str] = field(default_factory=list)


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q * (len(ordered) - 1)))]


def run_load(base: str, n: int, concurrency: int, seed: int, deadline: float) -> tuple[list[Outcome], int, float]:
    rng = random.Random(seed)
    goals = [[round(rng.uniform(0.1, 0.5), 4) for _ in range(3)] for _ in range(n)]
    next_index = iter(range(n))
    lock = threading.Lock()
    outcomes: list[Outcome] = []
    errors = 0
    limits = httpx.Limits(max_connections=concurrency + 5, max_keepalive_connections=concurrency + 5)

    def client_loop(client: httpx.Client) -> None:
        nonlocal errors
        while time.monotonic() < deadline:
            with lock:
                index = next(next_index, None)
            if index is None:
                return
            start = time.perf_counter()
            try:
                response = client.post("/designs", json={"goal": {"position": goals[index]}})
            except httpx.HTTPError:
                with lock:
                    errors += 1
                continue
            post_s = time.perf_counter() - start
            if response.status_code != 202:
                with lock:
                    errors += 1
                continue
            location = response.headers["location"]
            while time.monotonic() < deadline:
                time.sleep(POLL_S)
                try:
                    body = client.get(location).json()
                except (httpx.HTTPError, ValueError):
                    with lock:
                        errors += 1
                    continue
                if body["status"] in ("succeeded", "failed"):
                    with lock:
                        outcomes.append(Outcome(body["id"], post_s, time.perf_counter() - start, body["status"]))
                    break

    with httpx.Client(base_url=base, timeout=30, limits=limits) as client:
        started = time.perf_counter()
        with ThreadPoolExecutor(concurrency) as pool:
            for future in [pool.submit(client_loop, client) for _ in range(concurrency)]:
                future.result()
        wall_s = time.perf_counter() - started
    return outcomes, errors, wall_s


def check_database(env: dict[str, str], ids: list[int], report: Report) -> None:
    """Every id exists once, is final, and was claimed by exactly one delivery."""
    from sqlalchemy import func, select

    from app.core.config import Settings
    from app.core.db import dispose_engines, session_scope
    from app.models import Design

    settings = Settings(data_dir=Path(env["DATA_DIR"]), database_url=env.get("DATABASE_URL"),
                        redis_url=env.get("REDIS_URL"))
    with session_scope(settings) as session:
        rows = list(session.execute(select(Design.id, Design.status, Design.attempts, Design.image_status,
                                           Design.created_at, Design.started_at, Design.finished_at)
                                    .where(Design.id.in_(ids))))
        timed = [r for r in rows if r.started_at and r.finished_at]
        if timed:  # where the end-to-end time goes: waiting for a worker, then running
            report.queue_wait_p50_ms = 1000 * statistics.median(
                (r.started_at - r.created_at).total_seconds() for r in timed)
            report.run_p50_ms = 1000 * statistics.median(
                (r.finished_at - r.started_at).total_seconds() for r in timed)
        report.rows_in_database = len(rows)
        report.rows_unfinished = sum(1 for r in rows if r.status not in ("succeeded", "failed"))
        report.rows_run_more_than_once = sum(1 for r in rows if r.attempts != 1)
        report.images_ready_at_end = sum(1 for r in rows if r.image_status == "ready")
        total = session.scalar(select(func.count(Design.id))) or 0
        if total != len(ids) + WARM_UP:
            report.problems.append(f"the database holds {total} designs, {len(ids) + WARM_UP} were submitted")
    dispose_engines()


WARM_UP = 10


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--backend", choices=("embedded", "production"), default="embedded")
    parser.add_argument("--designs", type=int, default=500)
    parser.add_argument("--concurrency", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-s", type=float, default=600.0, help="give up (and stop everything) after this long")
    args = parser.parse_args()
    if not 1 <= args.designs <= 5000 or not 1 <= args.concurrency <= 200:
        parser.error("--designs must be in 1..5000 and --concurrency in 1..200")
    report = Report(args.backend, args.designs, args.concurrency)
    scratch = Path(tempfile.mkdtemp(prefix=f"armforge-load-{args.backend}-"))
    data_dir = scratch / "var"
    data_dir.mkdir()
    env = {**os.environ, "DATA_DIR": str(data_dir), "LOG_LEVEL": "WARNING"}
    deadline = time.monotonic() + args.max_s
    with ExitStack() as stack:
        if args.backend == "production":
            env["REDIS_URL"] = stack.enter_context(redis_server(scratch / "redis")).url
            env["DATABASE_URL"] = stack.enter_context(postgres_server(scratch / "postgres")).url
        base = stack.enter_context(service(env, data_dir)).base
        with httpx.Client(base_url=base, timeout=30) as client:  # warm both pool children
            for i in range(WARM_UP):
                location = client.post("/designs", json={"goal": {"position": [0.3, 0.2, 0.1 + 0.02 * i]}}).headers[
                    "location"]
                while client.get(location).json()["status"] not in ("succeeded", "failed"):
                    time.sleep(0.02)
        outcomes, report.http_errors, report.wall_s = run_load(base, args.designs, args.concurrency, args.seed,
                                                               deadline)
        ids = [o.id for o in outcomes]
        report.distinct_ids = len(set(ids))
        report.succeeded = sum(o.status == "succeeded" for o in outcomes)
        report.failed = sum(o.status == "failed" for o in outcomes)
        if outcomes:
            report.designs_per_s = len(outcomes) / report.wall_s
            report.post_p50_ms = 1000 * statistics.median(o.post_s for o in outcomes)
            report.post_p95_ms = 1000 * percentile([o.post_s for o in outcomes], 0.95)
            report.done_p50_ms = 1000 * statistics.median(o.done_s for o in outcomes)
            report.done_p95_ms = 1000 * percentile([o.done_s for o in outcomes], 0.95)
        report.load_average = os.getloadavg()[0]
        check_database(env, ids, report)
    if len(outcomes) != args.designs:
        report.problems.append(f"{args.designs - len(outcomes)} designs never finished (lost or timed out)")
    if report.distinct_ids != len(outcomes):
        report.problems.append("the API handed out the same id twice")
    if report.rows_in_database != len(outcomes) or report.rows_unfinished or report.rows_run_more_than_once:
        report.problems.append("database check failed (missing, unfinished or re-run rows)")
    if report.http_errors:
        report.problems.append(f"{report.http_errors} HTTP errors")
    if report.problems:
        report.problems.append(f"logs kept in {scratch}")
    else:
        shutil.rmtree(scratch, ignore_errors=True)
    print(json.dumps(asdict(report), indent=2))
    return 1 if report.problems else 0


if __name__ == "__main__":
    sys.exit(main())
