"""Register the shipped policies (armforge/policies/*.pt) on first start: `python -m worker.register_defaults`.

Each file becomes version 1 of a registry name equal to its file stem, with alias `default`, designing
in its mode (`shipped_mode`). A file whose bytes are already registered under that name is skipped,
so running this on every start is safe. It loads each artifact with armforge.rl.artifacts.load_policy
(which verifies it), so it runs as its own process, never inside the API.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

from sqlalchemy import select

from app.core.config import Settings, get_settings
from app.core.db import session_scope
from app.models import DEFAULT_DESIGNER_MODE, Policy, PolicyVersion
from app.services.registry import DEFAULT_ALIAS, put_artifact, register_version, set_alias
from armforge.designers import DEFAULT_DESIGNERS, DesignMode, shipped_policy_path
from armforge.designers import shipped_policies as shipped_names

log = logging.getLogger("armforge.worker")


def shipped_policies() -> list[Path]:
    """The shipped policy files (armforge.designers finds them)."""
    return [shipped_policy_path(name) for name in shipped_names()]


def shipped_mode(name: str) -> DesignMode:
    """The designer mode a shipped policy is registered with: its mode as one of the core's default
    designers (armforge.designers.DEFAULT_DESIGNERS: hebi-x-dqn, paper-mini-dqn design by search),
    else the registry's default, search. For hebi-x-hybrid (retrained 2026-12-17 morning), measured on the first
    200 goals of the validation stream (`scripts/bench_design.py --policy hebi-x-hybrid --mode M --goals 200
    --stream validation`, 2026-12-17, 05:26-05:28 UTC, load ~0.8): search reaches 100 % (greedy 97.5 %) with
    arms of 1.21 kg (greedy 1.26 kg), mean F 0.835 (greedy 0.802), at a median 61 ms of CPU per design (greedy
    7 ms); register a version with designer_mode "greedy" where that latency matters more."""
    modes = {str(spec.policy): spec.mode for spec in DEFAULT_DESIGNERS.values()}
    return modes.get(name, DEFAULT_DESIGNER_MODE)


def register_defaults(settings: Settings, paths: list[Path] | None = None,
                      refused: dict[str, str] | None = None) -> list[str]:
    """Register each policy file not yet in the registry; returns 'name@version' for each new one.

    A file the loader refuses (truncated, tampered, trained for another version of its catalog) is
    left out, its reason put in `refused` by file name and logged, so one stale policy does not stop
    the service: the others are served, and the stale one answers 422 "unknown policy" until fixed.
    """
    from armforge.errors import PolicyError
    from armforge.rl.artifacts import load_policy

    added: list[str] = []
    for path in shipped_policies() if paths is None else paths:
        try:
            artifact = load_policy(path)
        except PolicyError as exc:
            log.warning("not registering %s: %s", path.name, exc)
            if refused is not None:
                refused[path.name] = str(exc)
            continue
        data = path.read_bytes()
        name = path.stem.lower().replace(" ", "-")
        with session_scope(settings) as session:
            policy = session.scalar(select(Policy).where(Policy.name == name))
            digest = put_artifact(session=session, data=data)
            if policy is not None and any(v.sha256 == digest for v in policy.versions):
                continue
            meta = artifact.metadata
            version = register_version(session=session, name=name, data=data, algorithm=str(meta["algorithm"]),
                                       catalog=str(meta["catalog"]), metadata=meta,
                                       metrics=dict(meta.get("metrics") or {}), designer_mode=shipped_mode(name),
                                       source=f"shipped: {path.name}",
                                       description=f"Shipped {meta['algorithm']} policy ({path.name})")
            policy = session.get(Policy, version.policy_id)
            assert policy is not None
            if not any(a.alias == DEFAULT_ALIAS for a in policy.aliases):
                set_alias(session=session, name=name, alias=DEFAULT_ALIAS, version=version.version,
                          actor="register_defaults")
            added.append(f"{name}@{version.version}")
    return added


def main() -> int:
    settings = get_settings()
    refused: dict[str, str] = {}
    added = register_defaults(settings, refused=refused)
    with session_scope(settings) as session:
        total = session.scalar(select(PolicyVersion.id).limit(1)) is not None
    print(f"registered {', '.join(added) if added else 'nothing new'}"
          f"{'' if total else ' (no shipped policies found in armforge/policies/)'}")
    for name, reason in refused.items():
        print(f"not registered: {name}: {reason}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
