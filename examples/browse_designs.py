"""Browse past designs, newest first: `python examples/browse_designs.py [--reached] [--policy NAME]`."""

from __future__ import annotations

import argparse
import os
import sys

import httpx


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--reached", action="store_true", help="only designs that reach their goal")
    parser.add_argument("--policy", help="only designs by this registry policy")
    parser.add_argument("--limit", type=int, default=50, help="how many designs to show")
    args = parser.parse_args()
    params: dict[str, object] = {"limit": min(args.limit, 100)}
    if args.reached:
        params["reached"] = "true"
    if args.policy:
        params["policy"] = args.policy
    shown = 0
    with httpx.Client(base_url=os.environ.get("ARMFORGE_URL", "http://127.0.0.1:8000"), timeout=30) as client:
        while shown < args.limit:
            page = client.get("/designs", params=params).json()
            for d in page["items"]:
                goal = ", ".join(f"{v:.2f}" for v in d["goal"]["position"])
                policy = f"{d['policy']['name']}@{d['policy']['version']}" if d["policy"] else "-"
                outcome = d["status"] if d["status"] != "succeeded" else (
                    f"reached {1000 * d['position_error_m']:.1f} mm" if d["reached"] else "not reached")
                print(f"{d['id']:6d}  goal ({goal}) m  {policy:18s} {outcome}")
                shown += 1
            if not page["next_cursor"]:
                break
            params["cursor"] = page["next_cursor"]
    return 0


if __name__ == "__main__":
    sys.exit(main())
