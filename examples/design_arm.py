"""Request a design and save its picture and URDF: `python examples/design_arm.py 0.3 0.2 0.2`.

Needs a running service (`make run`); ARMFORGE_URL overrides http://127.0.0.1:8000.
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
    parser.add_argument("goal", nargs=3, type=float, metavar=("X", "Y", "Z"), help="goal position in m")
    parser.add_argument("--joints-weight", type=float, default=0.025, help="penalty per actuated joint")
    parser.add_argument("--mass-weight", type=float, default=0.1, help="penalty per kg")
    parser.add_argument("--policy", help="registry policy: name, name@version or name:alias")
    parser.add_argument("--out", type=Path, default=Path("."), help="folder for design-<id>.png / .urdf")
    args = parser.parse_args()
    body: dict[str, object] = {"goal": {"position": args.goal},
                               "weights": {"joints": args.joints_weight, "mass": args.mass_weight}}
    if args.policy:
        body["policy"] = args.policy
    with httpx.Client(base_url=os.environ.get("ARMFORGE_URL", "http://127.0.0.1:8000"), timeout=30) as client:
        response = client.post("/designs", json=body)
        if response.status_code != 202:
            print(f"refused ({response.status_code}): {response.json().get('detail')}", file=sys.stderr)
            return 1
        location = response.headers["location"]
        while True:
            design = client.get(location).json()
            if design["status"] in ("succeeded", "failed") and design["image_status"] != "pending":
                break
            if design["status"] == "failed":
                break
            time.sleep(float(response.headers.get("retry-after", "1")) / 10)
        if design["status"] == "failed":
            print(f"design {design['id']} failed: {design['error']}", file=sys.stderr)
            return 1
        modules = " -> ".join(m["name"] for m in design["arrangement"]["modules"])
        print(f"design {design['id']}: {modules}")
        print(f"reached: {design['reached']} (error {1000 * design['position_error_m']:.1f} mm), "
              f"{design['joints']} joints, {design['mass_kg']:.3f} kg, objective {design['objective']:.3f}")
        args.out.mkdir(parents=True, exist_ok=True)
        urdf = args.out / f"design-{design['id']}.urdf"
        urdf.write_text(client.get(design["links"]["urdf"]).text, encoding="utf-8")
        print(f"saved {urdf}")
        if design["image_status"] == "ready":
            image = args.out / f"design-{design['id']}.png"
            image.write_bytes(client.get(design["links"]["image"]).content)
            print(f"saved {image}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
