"""Service benchmark: `python scripts/bench_service.py [--backend embedded|production] [--json]`.

Starts what `make run` starts, in a temporary data directory (scripts/stack.py): migrations, the
shipped policies, a designs+training worker (prefork, 2 children), a renders worker (1 child, nice
10) and uvicorn on a free port, on the embedded default (filesystem broker, SQLite) or, with
`--backend production`, on a redis-server and a PostgreSQL 15 cluster started here. After a
warm-up it measures, over real HTTP with httpx:
- latency, one design at a time: POST /designs until GET says succeeded (image excluded), and until
  the image is ready (image included), polled every 5 ms;
- sustained throughput: N designs submitted by C concurrent clients, designs/s from the first POST
  until the last one succeeded, and until the last image was ready; CPU per design of each process
  group (from /proc) over both spans (`cpu_ms_per_design_until_done_*`: until the last succeeded);
- task latency, one at a time: a two-goal pick-and-place task (suite pick-place, test seed 2: goals on
  a table top, the gripper pointing down; docs/TASKS.md) from POST until succeeded and until its
  picture (every pose) is ready;
- with `--task-share F`, that share of the throughput designs are such tasks (the rest single goals).
Goals are drawn uniformly from the paper's box (0.1..0.5 m per axis) with a fixed seed. The bench
client sends an API key, so the per-client rate limit (which it would exceed at once) does not apply;
`--limiter` measures what the limit costs an anonymous request instead:
- one bucket update (`take`) on the database (SQLite here; PostgreSQL with --backend production) and
  on Redis (production), in-process, over 100 clients in turn;
- POST /designs in-process (FastAPI TestClient, filesystem broker or Redis, no worker), with the limit
  on and off (one app, its settings swapped request by request in ABBA order), medians.
`--checkpoint-copy` times copying a training checkpoint into the database and restoring it.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import random
import shutil
import statistics
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from scripts.stack import postgres_server, process_stats, redis_server, service  # noqa: E402 (needs ROOT on the path)

POLL_S = 0.005
LOAD_POLL_S = 0.2


def goals(n: int, seed: int) -> list[list[float]]:
    rng = random.Random(seed)
    return [[round(rng.uniform(0.1, 0.5), 4) for _ in range(3)] for _ in range(n)]


def limiter_cost(env: dict[str, str], scratch: Path, rounds: int = 5, per_round: int = 200) -> dict[str, float]:
    """Microseconds per bucket update, and POST /designs medians with the limit on and off (ms)."""
    from fastapi.testclient import TestClient

    from app.core import migrate
    from app.core.config import Settings
    from app.core.db import dispose_engines
    from app.core.ratelimit import DatabaseLimiter, RedisLimiter
    from app.main import create_app

    base = {"data_dir": scratch / "limiter", "database_url": env.get("DATABASE_URL"), "redis_url": env.get("REDIS_URL"),
            "max_backlog": 10**6}  # no worker drains the queue here
    settings = Settings(**base)  # type: ignore[arg-type]
    migrate.upgrade(settings)
    result: dict[str, float] = {}
    limiters: dict[str, Any] = {"database": DatabaseLimiter(settings)}
    if settings.redis_url:
        limiters["redis"] = RedisLimiter(settings, settings.redis_url)
    for name, limiter in limiters.items():
        now = time.time()
        limiter.take("ip:warm-up", now)
        start = time.perf_counter()
        for i in range(rounds * per_round):
            limiter.take(f"ip:198.18.0.{i % 100}", now + i * 0.01)
        result[f"take_us_{name}"] = 1e6 * (time.perf_counter() - start) / (rounds * per_round)
    timings: dict[str, list[float]] = {"on": [], "off": []}
    # One app, its settings swapped request by request (ABBA order): two apps side by side disturbed
    # each other's timings (one's session teardown overlapping the other's request) by more than the
    # difference being measured.
    modes = {"on": Settings(**base, trusted_proxies="127.0.0.1"),  # type: ignore[arg-type]
             "off": Settings(**base, trusted_proxies="127.0.0.1", rate_limit_per_s=0)}  # type: ignore[arg-type]
    app = create_app(modes["on"])
    peer = ("127.0.0.1", 50000)  # a trusted proxy: each X-Forwarded-For address is a client of its own
    with TestClient(app, client=peer) as client:
        for i in range(rounds * per_round):
            for mode in ("on", "off") if i % 2 == 0 else ("off", "on"):
                app.state.settings = modes[mode]
                start = time.perf_counter()
                response = client.post("/designs", json={"goal": {"position": [0.3, 0.2, 0.2]}},
                                       headers={"X-Forwarded-For": f"198.18.1.{i % 100}"})
                timings[mode].append(time.perf_counter() - start)
                if response.status_code != 202:
                    raise RuntimeError(f"POST /designs answered {response.status_code}: {response.text}")
    dispose_engines()
    for mode, values in timings.items():
        result[f"post_ms_limit_{mode}"] = 1000 * statistics.median(values)
    result["post_ms_limit_cost"] = result["post_ms_limit_on"] - result["post_ms_limit_off"]
    return result


def checkpoint_copy_cost(env: dict[str, str], scratch: Path, sizes_mb: tuple[int, ...] = (4, 16, 50),
                         repeats: int = 3) -> dict[str, float]:
    """Seconds to copy a training checkpoint of each size into the artifact store and to restore it
    (worker/checkpoints.py's store and restore), median of `repeats`; random bytes stand in for a
    checkpoint (a DQN's is ~4 MB at episode 250, ~16 MB at 1,000, growing with its replay buffer)."""
    from app.core import migrate
    from app.core.config import Settings
    from app.core.db import dispose_engines, session_scope
    from app.models import TrainingJob, utcnow
    from worker import checkpoints

    settings = Settings(data_dir=scratch / "checkpoints", database_url=env.get("DATABASE_URL"))
    migrate.upgrade(settings)
    with session_scope(settings) as session:
        job = TrainingJob(algorithm="dqn", catalog="hebi-x", episodes=10, seed=0, weights={}, policy_name="x",
                          status="running", lease_owner="bench", attempts=1, heartbeat_at=utcnow())
        session.add(job)
        session.flush()
        job_id = job.id
    result: dict[str, float] = {}
    for size in sizes_mb:
        stores, restores = [], []
        for repeat in range(repeats):
            data = os.urandom(size * 2**20)
            start = time.perf_counter()
            assert checkpoints.store(settings, job_id, "bench", data, repeat + 1)
            stores.append(time.perf_counter() - start)
            target = scratch / "restored" / "checkpoint.pt"
            target.unlink(missing_ok=True)
            start = time.perf_counter()
            checkpoints.restore(settings, job_id, target)
            restores.append(time.perf_counter() - start)
        result[f"store_s_{size}mb"] = statistics.median(stores)
        result[f"restore_s_{size}mb"] = statistics.median(restores)
    dispose_engines()
    return result


def pick_place_tasks(n: int) -> list[dict[str, Any]]:
    """The first n tasks of the pick-place suite's test stream (seed 2), as the API's task JSON."""
    from armforge.experiments.suites import generate

    return [entry.task.to_json() for entry in generate("pick-place", 2, n)]


def request_body(item: list[float] | dict[str, Any]) -> dict[str, Any]:
    """A goal (three numbers) or a task (task JSON) as a POST /designs body."""
    return {"task": item} if isinstance(item, dict) else {"goal": {"position": item}}


def mix(goal_list: list[list[float]], tasks: list[dict[str, Any]], share: float,
        seed: int) -> list[list[float] | dict[str, Any]]:
    """Replace `share` of the goals, at seeded places, by tasks (cycled)."""
    items: list[list[float] | dict[str, Any]] = list(goal_list)
    if not tasks or share <= 0:
        return items
    places = random.Random(seed).sample(range(len(items)), round(share * len(items)))
    for k, place in enumerate(sorted(places)):
        items[place] = tasks[k % len(tasks)]
    return items


def one(client: httpx.Client, item: list[float] | dict[str, Any], timeout_s: float = 60) -> dict[str, float | bool]:
    """Seconds from POST to succeeded and to image ready, for one design (a goal or a task); a design
    unfinished (or its picture still pending) after `timeout_s` is an error."""
    start = time.perf_counter()
    response = client.post("/designs", json=request_body(item))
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
        if now > timeout_s:
            raise RuntimeError(f"design {location} stuck: {body}")
        time.sleep(POLL_S)


def group_cpu_s(pgid: int) -> float:
    """CPU seconds (user + system) used so far by the live processes of one process group.

    Also counts the direct children of the group's leader that moved to groups of their own, as
    each PostgreSQL backend does (the postmaster's children call setsid).
    """
    ticks = os.sysconf("SC_CLK_TCK")
    return sum((int(fields[11]) + int(fields[12])) / ticks for _, fields in process_stats()
               if pgid in (int(fields[1]), int(fields[2])))  # the parent's pid, the process group


def throughput(base: str, goal_list: list[list[float] | dict[str, Any]], concurrency: int,
               groups: dict[str, int] | None = None, headers: dict[str, str] | None = None,
               wait_for_images: bool = True) -> dict[str, float]:
    """N designs posted by `concurrency` clients; rates from the first POST to the last finish.

    Each design's finish is the server's `finished_at`. The poller waits on one design at a time,
    oldest first (designs finish about in order), so it adds a few requests a second rather than
    becoming part of the load it measures; images are waited for the same way, afterwards.
    """
    groups = groups or {}
    cpu_before = {name: group_cpu_s(pgid) for name, pgid in groups.items()}
    client_before = time.process_time()
    with httpx.Client(base_url=base, timeout=30, headers=headers) as client:
        start, start_wall = time.perf_counter(), time.time()
        with ThreadPoolExecutor(concurrency) as pool:
            ids = list(pool.map(lambda g: client.post("/designs", json=request_body(g)).json()["id"], goal_list))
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
        cpu_done = {name: group_cpu_s(pgid) for name, pgid in groups.items()}
        client_done = time.process_time()
        for design_id in sorted(ids) if wait_for_images else ():
            wait_for(design_id, lambda b: b["image_status"] != "pending")
        image_at = time.perf_counter() - start
    n = len(goal_list)
    done_at = max(finished) - start_wall
    cpu = {f"cpu_ms_per_design_{name}": 1000 * (group_cpu_s(pgid) - cpu_before[name]) / n
           for name, pgid in groups.items()}
    cpu["cpu_ms_per_design_bench_client"] = 1000 * (time.process_time() - client_before) / n
    # The same until the last design succeeded (the pictures still drawing then): what the designs
    # themselves cost; the figures above include the idle polling while the pictures catch up.
    cpu.update({f"cpu_ms_per_design_until_done_{name}": 1000 * (cpu_done[name] - cpu_before[name]) / n
                for name in groups})
    cpu["cpu_ms_per_design_until_done_bench_client"] = 1000 * (client_done - client_before) / n
    tasks = sum(isinstance(item, dict) for item in goal_list)
    images = {"designs_with_image_per_s": n / image_at} if wait_for_images else {}
    return {"designs": n, "tasks_in_mix": tasks, "concurrency": concurrency, "reached_under_load": reached,
            "posted_per_s": n / posted_s, "designs_per_s": n / done_at, **images, "wall_s": image_at, **cpu}


def task_latency(samples: list[dict[str, float | bool]]) -> dict[str, float | int]:
    """p50/p95 of the task samples (ms), and how many succeeded and reached every goal."""
    if not samples:
        return {}
    done = sorted(float(s["done_s"]) for s in samples)
    image = sorted(float(s["image_s"]) for s in samples)
    return {"task_samples": len(samples), "task_p50_ms_image_excluded": 1000 * statistics.median(done),
            "task_p95_ms_image_excluded": 1000 * done[int(0.95 * (len(done) - 1))],
            "task_p50_ms_with_image": 1000 * statistics.median(image),
            "task_succeeded": sum(bool(s["ok"]) for s in samples),
            "task_reached": sum(bool(s["reached"]) for s in samples)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--backend", choices=("embedded", "production"), default="embedded")
    parser.add_argument("--latency-samples", type=int, default=50)
    parser.add_argument("--designs", type=int, default=200)
    parser.add_argument("--concurrency", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--task-samples", type=int, default=30,
                        help="two-goal pick-and-place tasks timed one at a time (0: none)")
    parser.add_argument("--task-share", type=float, default=0.0,
                        help="share of the throughput designs that are pick-and-place tasks (default 0)")
    parser.add_argument("--no-image-wait", action="store_true",
                        help="end the throughput part when the last design succeeded, not when the last picture is "
                             "drawn (on a busy machine the lowered renders worker can take many minutes)")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--limiter", action="store_true", help="measure the rate limiter's cost instead")
    parser.add_argument("--checkpoint-copy", action="store_true",
                        help="measure copying training checkpoints into the database instead")
    args = parser.parse_args()
    scratch = Path(tempfile.mkdtemp(prefix=f"armforge-bench-{args.backend}-"))
    data_dir = scratch / "var"
    data_dir.mkdir()
    key = "afk_bench_" + os.urandom(16).hex()
    env = {**os.environ, "DATA_DIR": str(data_dir), "API_KEY": key}
    servers: dict[str, int] = {}
    with ExitStack() as stack:
        if args.backend == "production":
            redis = stack.enter_context(redis_server(scratch / "redis"))
            postgres = stack.enter_context(postgres_server(scratch / "postgres"))
            env["REDIS_URL"], env["DATABASE_URL"] = redis.url, postgres.url
            servers = {"redis": redis.pgid, "postgres": postgres.pgid}
        if args.limiter or args.checkpoint_copy:
            measured = limiter_cost(env, scratch) if args.limiter else checkpoint_copy_cost(env, scratch)
            cost: dict[str, Any] = {"backend": args.backend, **measured, "load_average": os.getloadavg()[0]}
            print(json.dumps(cost, indent=2))
            shutil.rmtree(scratch, ignore_errors=True)
            return 0
        running = stack.enter_context(service(env, data_dir, ready_timeout_s=120))
        with httpx.Client(base_url=running.base, timeout=30, headers={"X-API-Key": key}) as client:
            for goal in goals(10, args.seed + 1):  # warm both pool children (and the renders worker, whose
                one(client, goal, timeout_s=600)  # first picture waits for its start on a busy machine)
            samples = [one(client, g) for g in goals(args.latency_samples, args.seed)]
            tasks = pick_place_tasks(max(args.task_samples, 10 if args.task_share > 0 else 0))
            for task in tasks[:2]:  # the task paths warm
                one(client, task)
            task_samples = [one(client, t) for t in tasks[:args.task_samples]]
        done = sorted(s["done_s"] for s in samples)
        image = sorted(s["image_s"] for s in samples)
        load = throughput(running.base, mix(goals(args.designs, args.seed + 2), tasks, args.task_share, args.seed),
                          args.concurrency, {**running.groups(), **servers}, headers={"X-API-Key": key},
                          wait_for_images=not args.no_image_wait)
        result: dict[str, Any] = {
            "backend": args.backend,
            "latency_samples": len(samples),
            "p50_ms_image_excluded": 1000 * statistics.median(done),
            "p95_ms_image_excluded": 1000 * done[int(0.95 * (len(done) - 1))],
            "p50_ms_with_image": 1000 * statistics.median(image),
            "p95_ms_with_image": 1000 * image[int(0.95 * (len(image) - 1))],
            "succeeded": sum(bool(s["ok"]) for s in samples), "reached": sum(bool(s["reached"]) for s in samples),
            "images_ready": sum(bool(s["image_ok"]) for s in samples),
            **task_latency(task_samples), **load,
            "load_average": os.getloadavg()[0],
        }
    shutil.rmtree(scratch, ignore_errors=True)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for key, value in result.items():
            print(f"{key:28s} {value:.1f}" if isinstance(value, float) else f"{key:28s} {value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
