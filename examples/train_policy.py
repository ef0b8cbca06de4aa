"""Submit a training job and follow its progress: `python examples/train_policy.py --episodes 200`.

Needs the API key (`make run` writes it to var/api-key; ARMFORGE_API_KEY overrides). Ctrl-C cancels
the job. When it succeeds the new registry version is printed; point an alias at it with
`PUT /policies/{name}/aliases/default`.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import httpx


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--algorithm", default="dqn", choices=["dqn", "sac-relaxed", "hybrid"])
    parser.add_argument("--catalog", default="hebi-x")
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--name", help="registry name for the trained policy (default: the algorithm)")
    args = parser.parse_args()
    key = os.environ.get("ARMFORGE_API_KEY") or Path("var/api-key").read_text().strip()
    headers = {"Authorization": f"Bearer {key}"}
    body: dict[str, object] = {"algorithm": args.algorithm, "catalog": args.catalog, "episodes": args.episodes,
                               "seed": args.seed}
    if args.name:
        body["policy_name"] = args.name
    with httpx.Client(base_url=os.environ.get("ARMFORGE_URL", "http://127.0.0.1:8000"), timeout=30) as client:
        response = client.post("/training-jobs", json=body, headers=headers)
        if response.status_code != 202:
            print(f"refused ({response.status_code}): {response.json().get('detail')}", file=sys.stderr)
            return 1
        location = response.headers["location"]
        print(f"training job {response.json()['id']} queued")
        try:
            while True:
                job = client.get(location).json()
                p = job["progress"]
                validation = "-" if p["validation_success"] is None else f"{p['validation_success']:.0%}"
                reward = "-" if p["recent_reward"] is None else f"{p['recent_reward']:.3f}"
                print(f"\r{job['status']:9s} episode {p['episode']}/{p['total']}  reward {reward}  "
                      f"validation {validation}   ", end="", flush=True)
                if job["status"] in ("succeeded", "failed", "cancelled"):
                    print()
                    break
                time.sleep(1)
        except KeyboardInterrupt:
            client.post(f"{location}/cancel", headers=headers)
            print("\ncancel requested")
            return 130
        if job["status"] != "succeeded":
            print(f"job ended {job['status']}: {job['error']}", file=sys.stderr)
            return 1
        print(f"registered {job['policy']['name']}@{job['policy']['version']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
