"""The files training leaves behind: policy artifacts (the format designs are made from), checkpoints
(what a re-delivered job resumes from) and numpy RNG state inside them.

A policy artifact is ONE torch file, `{"metadata": JSON text, "state_dicts": {net: {name: tensor}}}`,
read with `torch.load(..., weights_only=True)` (no pickled code), whose metadata records the sha256 of
its tensors: `load_policy` refuses a missing, truncated, tampered or wrong-catalog file. Both kinds
of file are written atomically (temporary file, fsync, `os.replace`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import os
import platform
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from armforge import __version__
from armforge.catalog import Catalog, load_catalog
from armforge.errors import ConfigError, PolicyError
from armforge.objective import Weights

ARTIFACT_FORMAT = 1
CHECKPOINT_NAME = "checkpoint.pt"
POLICY_NAME = "policy.pt"


# --- checkpoints ---------------------------------------------------------------------------------------

def _atomic_torch_save(obj: Any, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with tmp.open("wb") as handle:
        torch.save(obj, handle)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)


def save_checkpoint(path: Path, state: Mapping[str, Any]) -> None:
    """Write a checkpoint atomically (temp file then os.replace): a crash never leaves half a file.

    `state` may hold tensors, numpy arrays (stored as tensors), and JSON-like values.
    """
    _atomic_torch_save(_to_storable(state), path)


def load_checkpoint(path: Path) -> dict[str, Any]:
    """A checkpoint written by save_checkpoint (numpy arrays come back as numpy arrays)."""
    if not path.exists():
        raise ConfigError(f"cannot resume: no checkpoint at {path}")
    try:
        raw = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unpickling failure means a bad file
        raise ConfigError(f"cannot resume: checkpoint {path} is unreadable ({type(exc).__name__})") from None
    restored: dict[str, Any] = _from_storable(raw)
    return restored


def _to_storable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        # save_checkpoint writes the tensor before returning, so a contiguous, writeable array is shared,
        # not copied (a replay buffer is tens of MB: its copies were half the cost of a checkpoint)
        shared = value.flags.c_contiguous and value.flags.writeable
        return {"__ndarray__": torch.from_numpy(value if shared else np.ascontiguousarray(value).copy())}
    if isinstance(value, Mapping):
        return {k: _to_storable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_to_storable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def _from_storable(value: Any) -> Any:
    if isinstance(value, dict):
        if set(value) == {"__ndarray__"}:
            return value["__ndarray__"].numpy()
        return {k: _from_storable(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_from_storable(v) for v in value]
    return value


def numpy_rng_state(rng: np.random.Generator) -> str:
    """A Generator's full state as JSON text (its 128-bit integers survive exactly)."""
    return json.dumps(rng.bit_generator.state)


def restore_numpy_rng(rng: np.random.Generator, state: str) -> None:
    rng.bit_generator.state = json.loads(state)


# --- policy artifacts ---------------------------------------------------------------------------------

StateDicts = dict[str, dict[str, torch.Tensor]]


def tensor_checksum(state_dicts: StateDicts) -> str:
    """sha256 over every tensor's name, dtype, shape and bytes, in sorted order."""
    digest = hashlib.sha256()
    for net in sorted(state_dicts):
        for name in sorted(state_dicts[net]):
            tensor = state_dicts[net][name].detach().cpu().contiguous()
            digest.update(f"{net}/{name}|{tensor.dtype}|{tuple(tensor.shape)}|".encode())
            digest.update(tensor.view(torch.uint8).numpy().tobytes() if tensor.numel() else b"")
    return digest.hexdigest()


@dataclass(frozen=True)
class PolicyArtifact:
    """A verified policy file: its networks' state_dicts and its metadata."""

    path: Path
    metadata: dict[str, Any]
    state_dicts: StateDicts
    sha256: str
    """sha256 of the file's bytes: the version a design records."""

    @property
    def algorithm(self) -> str:
        return str(self.metadata["algorithm"])

    @property
    def reads_weights(self) -> bool:
        """Whether its networks read the design's weights (metadata "inputs" lists "weights")."""
        return "weights" in (self.metadata.get("inputs") or [])


def training_platform() -> dict[str, str]:
    """Where a run trained: torch's version, the vector instruction set its CPU kernels used, and the CPU model.
    The same command and seed give the same tensors only where these agree: torch's kernels round differently per
    instruction set, and training turns one rounding into a different run (docs/BENCHMARKS.md, "a second
    machine")."""
    model = platform.processor() or platform.machine()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        for line in cpuinfo.read_text(errors="replace").splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    return {"torch": torch.__version__, "cpu_capability": torch.backends.cpu.get_cpu_capability(), "cpu": model}


def policy_metadata(*, algorithm: str, catalog: Catalog, hyperparameters: Any, weights: Weights,
                    seed: int, episodes: int, metrics: Mapping[str, Any], command: str | None,
                    extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The metadata every artifact carries (hyperparameters may be a dataclass or a dict)."""
    if dataclasses.is_dataclass(hyperparameters) and not isinstance(hyperparameters, type):
        hp = dataclasses.asdict(hyperparameters)
    else:
        hp = dict(hyperparameters)
    meta = {
        "format": ARTIFACT_FORMAT,
        "algorithm": algorithm,
        "catalog": catalog.name,
        "catalog_sha256": catalog.sha256,
        "modules": catalog.names(),
        "hyperparameters": hp,
        "weights": {"joints": weights.joints, "mass": weights.mass},
        "seed": seed,
        "episodes": episodes,
        "metrics": dict(metrics),
        "armforge_version": __version__,
        "command": command,
        "trained_on": training_platform(),
    }
    meta.update(extra or {})
    return meta


def save_policy(path: Path, state_dicts: StateDicts, metadata: Mapping[str, Any]) -> Path:
    """Write ONE artifact atomically: {"metadata": JSON text with tensor_sha256, "state_dicts": ...}."""
    clean = {net: {k: v.detach().cpu().clone() for k, v in sd.items()} for net, sd in state_dicts.items()}
    meta = dict(metadata)
    meta["tensor_sha256"] = tensor_checksum(clean)
    text = json.dumps(meta, sort_keys=True, allow_nan=False)
    _atomic_torch_save({"metadata": text, "state_dicts": clean}, path)
    return path


def load_policy(path: str | Path, *, catalog: Catalog | None = None) -> PolicyArtifact:
    """A verified artifact; PolicyError for a missing, truncated, tampered or wrong-catalog file.

    The catalog check: against `catalog` when given, else against the built-in catalog of the
    recorded name when there is one.
    """
    path = Path(path)
    if not path.is_file():
        raise PolicyError(f"policy file {path} does not exist")
    data = path.read_bytes()
    try:
        raw = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any load failure means the file is not a sound artifact
        raise PolicyError(f"{path} is not a readable policy artifact (truncated or corrupted: "
                          f"{type(exc).__name__})") from None
    if not isinstance(raw, dict) or not isinstance(raw.get("metadata"), str) or not isinstance(
            raw.get("state_dicts"), dict):
        raise PolicyError(f"{path} is not a policy artifact (no metadata / state_dicts)")
    try:
        metadata = json.loads(raw["metadata"])
    except json.JSONDecodeError:
        raise PolicyError(f"{path}: policy metadata is not valid JSON (tampered?)") from None
    state_dicts = raw["state_dicts"]
    for key in ("algorithm", "catalog", "catalog_sha256", "tensor_sha256"):
        if key not in metadata:
            raise PolicyError(f"{path}: policy metadata lacks {key!r}")
    if not all(isinstance(sd, dict) and all(isinstance(t, torch.Tensor) for t in sd.values())
               for sd in state_dicts.values()):
        raise PolicyError(f"{path}: policy state_dicts hold something other than tensors")
    if tensor_checksum(state_dicts) != metadata["tensor_sha256"]:
        raise PolicyError(f"{path}: policy weights do not match their recorded checksum "
                          "(tampered or corrupted)")
    expected = catalog
    if expected is None:
        try:
            expected = load_catalog(metadata["catalog"])
        except Exception:  # noqa: BLE001 - a user catalog by path may be gone; checked by the caller then
            expected = None
    if expected is not None and expected.sha256 != metadata["catalog_sha256"]:
        raise PolicyError(f"{path}: policy was trained for catalog {metadata['catalog']!r} "
                          f"(sha256 {metadata['catalog_sha256'][:12]}), not catalog {expected.name!r} "
                          f"(sha256 {expected.sha256[:12]})")
    return PolicyArtifact(path, metadata, state_dicts, hashlib.sha256(data).hexdigest())
