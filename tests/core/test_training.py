"""Training infrastructure: dispatch, config parsing, checkpoints, metrics, verified policy artifacts."""

from __future__ import annotations

import ast
import dataclasses
import inspect
import json
import subprocess
import sys
import typing
from pathlib import Path
from typing import get_args

import jsonschema
import numpy as np
import pytest
import torch

from armforge.catalog import load_catalog
from armforge.errors import ConfigError, PolicyError
from armforge.objective import Weights
from armforge.rl import configs
from armforge.rl.artifacts import (
    load_checkpoint,
    load_policy,
    numpy_rng_state,
    policy_metadata,
    restore_numpy_rng,
    save_checkpoint,
    save_policy,
)
from armforge.rl.configs import (
    CONFIGS,
    RELATED_FIELDS,
    Algorithm,
    DQNConfig,
    HybridConfig,
    HyperparameterError,
    SACConfig,
    config_for,
    json_schema,
    make_config,
)
from armforge.rl.training import ALGORITHMS, MetricsLog, train


def test_configs_import_without_torch() -> None:
    """The API validates hyperparameters with these classes and must not pull in torch (or pybullet)."""
    probe = ("import sys, armforge.rl.configs; "
             "print(sorted(m for m in ('torch', 'pybullet', 'gymnasium', 'mujoco') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_every_algorithm_has_one_config() -> None:
    assert list(CONFIGS) == list(ALGORITHMS) == list(get_args(Algorithm))


@pytest.mark.parametrize("algorithm", list(CONFIGS))
def test_every_config_field_has_a_docstring_and_defaults_validate(algorithm: str) -> None:
    cls = CONFIGS[algorithm]
    tree = ast.parse(inspect.getsource(configs))
    names = {c.__name__ for c in cls.__mro__}  # the class and the groups it shares (TaskMixConfig)
    bodies = [n.body for n in tree.body if isinstance(n, ast.ClassDef) and n.name in names]
    documented = {stmt.target.id for body in bodies for stmt, after in zip(body, body[1:], strict=False)
                  if isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name)
                  and isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant)
                  and isinstance(after.value.value, str) and after.value.value.strip()}
    assert documented == {f.name for f in dataclasses.fields(cls)} == set(configs.field_docs(cls))
    assert config_for(algorithm, None) == cls()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cls().gamma = 0.5  # type: ignore[misc]


def test_the_hybrid_declares_its_sac_fields_as_sac_does() -> None:
    """HybridConfig.sac() builds a SACConfig from these fields: equal bounds keep the API's schema for
    the hybrid from accepting what SACConfig refuses."""
    sac, hybrid = configs._fields(SACConfig), configs._fields(HybridConfig)
    shared = set(sac) & set(hybrid) - {"her", "validate_every", "checkpoint_every", "stats_window"}
    assert {"hidden", "batch_size", "buffer_size", "tau", "log_std_min", "log_std_max"} <= shared
    assert {name: hybrid[name] for name in shared} == {name: sac[name] for name in shared}


TASK_MIX = ["envs", "sample_weights", "multi_goal_share", "max_train_goals", "axis_share", "payload_share",
            "max_payload_kg", "goal_width"]


@pytest.mark.parametrize("cls", [DQNConfig, HybridConfig])
def test_the_task_mix_fields_are_declared_once_and_named_flat(cls: type[configs.Config]) -> None:
    """DQNConfig and HybridConfig take the task-mix fields from one group; a request still names each one
    flat, gets its default, and a bad value is refused naming it (the API's 422 per hyperparameter)."""
    assert [f.name for f in dataclasses.fields(configs.TaskMixConfig)] == TASK_MIX
    declaring = [c for c in cls.__mro__ if set(TASK_MIX) & set(c.__dict__.get("__annotations__", {}))]
    # HybridConfig re-declares one of them, only for its default: it conditions on the weights when asked
    # (sample_weights false by default, what the shipped hebi-x-hybrid trained with)
    overrides = {c: set(TASK_MIX) & set(c.__dict__.get("__annotations__", {})) for c in declaring[:-1]}
    assert declaring[-1] is configs.TaskMixConfig
    assert overrides == ({} if cls is DQNConfig else {HybridConfig: {"sample_weights"}})
    assert cls().sample_weights is (cls is DQNConfig)
    assert [f.name for f in dataclasses.fields(cls)][-len(TASK_MIX):] == TASK_MIX  # after the algorithm's own
    assert set(TASK_MIX) <= {f.name for f in dataclasses.fields(cls)}
    assert set(TASK_MIX) <= set(json_schema(cls)["properties"]) and set(TASK_MIX) <= set(configs.field_docs(cls))
    cfg = make_config(cls, {"envs": 4, "axis_share": 0, "goal_width": 16})
    assert (cfg.envs, cfg.axis_share, cfg.goal_width, cfg.max_train_goals) == (4, 0.0, 16, 3)
    assert isinstance(cfg.axis_share, float)
    for name, bad in [("multi_goal_share", 1.5), ("envs", 0), ("sample_weights", 1), ("max_train_goals", 9)]:
        with pytest.raises(HyperparameterError) as caught:
            make_config(cls, {name: bad})
        assert caught.value.field == name and str(caught.value).startswith(f"{name} ")

def test_make_config_parses_json_values() -> None:
    cfg = make_config(DQNConfig, {"learning_rate": 1, "hidden": [8, 8], "her": False, "goal_m": [0.3, 0, 0.2],
                                  "batch_size": 64.0})
    assert cfg == DQNConfig(learning_rate=1.0, hidden=(8, 8), her=False, goal_m=(0.3, 0.0, 0.2), batch_size=64)
    assert isinstance(cfg.learning_rate, float) and isinstance(cfg.goal_m[1], float)
    assert type(cfg.batch_size) is int  # JSON has one number type: 64.0 is the integer 64


@pytest.mark.parametrize(("values", "field", "message"), [
    ({"bogus": 1, "zeta": 2}, "bogus", "unknown hyperparameter.*bogus, zeta.*known: hidden"),
    ({f"x{i}": 1 for i in range(9)}, "x0", "x0, x1, x2, x3, x4 and 4 more"),
    ({"batch_size": 1.5}, "batch_size", "batch_size must be an integer"),
    ({"batch_size": True}, "batch_size", "batch_size must be an integer"),
    ({"learning_rate": float("nan")}, "learning_rate", "learning_rate must be a finite number"),
    ({"learning_rate": "0.001"}, "learning_rate", "learning_rate must be a finite number"),
    ({"her": 1}, "her", "her must be true or false"),
    ({"hidden": [1, "x"]}, "hidden", r"hidden must be a list of 1 to 8 integers, each in \[1, 4096\]"),
    ({"hidden": 64}, "hidden", "hidden must be a list of 1 to 8 integers"),
    ({"hidden": []}, "hidden", "hidden must be a list of 1 to 8 integers"),
    ({"hidden": [8] * 9}, "hidden", "hidden must be a list of 1 to 8 integers"),  # a network's size is capped
    ({"hidden": [8, 5000]}, "hidden", "hidden must be a list of 1 to 8 integers"),
    ({"max_grad_norm": 10**400}, "max_grad_norm", r"must be a finite number \(got 1000000"),  # no OverflowError
    ({"learning_rate": 2.0}, "learning_rate", r"learning_rate must be in \(0, 1\] \(got 2.0\)"),
    ({"learning_rate": 0}, "learning_rate", r"learning_rate must be in \(0, 1\]"),
    ({"learning_starts": 0}, "learning_starts", "learning_starts must be >= 1"),
    ({"buffer_size": 10**12}, "buffer_size", r"buffer_size must be in \[1, 10000000\]"),
    ({"temperature_min": 0.9}, "temperature_min", "temperature_min must be at most temperature_start"),
    ({"goal_m": [0.3, 0.2]}, "goal_m", r"goal_m must be a list of 0 or 3 numbers, each in \[-3, 3\]"),
    ({"goal_m": [0.3, 0.2, 9.0]}, "goal_m", "goal_m must be a list of 0 or 3 numbers"),
])
def test_make_config_names_the_bad_field(values: dict[str, object], field: str, message: str) -> None:
    with pytest.raises(HyperparameterError, match=message) as caught:
        make_config(DQNConfig, values)
    assert caught.value.field == field and isinstance(caught.value, ConfigError)


@pytest.mark.parametrize("cls", list(CONFIGS.values()), ids=lambda c: c.__name__)
def test_related_rules_name_the_first_field_of_their_pair(cls: type[configs.Config]) -> None:
    violations = {("temperature_min", "temperature_start"): {"temperature_min": 0.4, "temperature_start": 0.3},
                  ("buffer_size", "batch_size"): {"buffer_size": 100, "batch_size": 200},
                  ("log_std_min", "log_std_max"): {"log_std_min": 1.0, "log_std_max": 1.0}}
    for pair in RELATED_FIELDS[cls]:
        with pytest.raises(HyperparameterError) as caught:
            make_config(cls, violations[pair])
        assert caught.value.field == pair[0]
    assert not set(violations) - {p for rules in RELATED_FIELDS.values() for p in rules}


@pytest.mark.parametrize("cls", list(CONFIGS.values()), ids=lambda c: c.__name__)
def test_the_json_schema_accepts_exactly_what_the_config_accepts(cls: type[configs.Config]) -> None:
    """At each bound of each field, on both sides: the schema and the config agree (the rules relating
    two fields, which JSON Schema cannot state, are left out: their partner is set to fit)."""
    schema = json_schema(cls)
    validator = jsonschema.Draft202012Validator(schema)
    assert validator.is_valid(json.loads(json.dumps(dataclasses.asdict(cls()))))  # tuples as JSON lists
    assert not validator.is_valid({"no_such_field": 1}) and not validator.is_valid({"her": 1})
    checked = 0
    for name, (kind, bounds) in configs._fields(cls).items():
        if bounds is None:
            continue
        integer = kind is int or (typing.get_origin(kind) is tuple and typing.get_args(kind)[0] is int)
        step = 1 if integer else 1e-9
        edges = [(e, not open_) for e, open_ in ((bounds.low, bounds.low_open), (bounds.high, bounds.high_open))
                 if e is not None]
        samples = [(e, inside) for e, inside in edges]
        samples += [(e - step if e == bounds.low else e + step, False) for e, _ in edges]
        samples += [(e + step if e == bounds.low else e - step, True) for e, _ in edges]
        for number, expected in samples:
            value: object = int(number) if integer else float(number)
            if bounds.lengths:
                value = [value] * max(bounds.lengths)
            partner = {"temperature_min": {"temperature_start": 10.0}, "temperature_start": {"temperature_min": 1e-12},
                       "log_std_min": {"log_std_max": 5.0}, "log_std_max": {"log_std_min": -20.0},
                       "buffer_size": {"batch_size": 1}, "batch_size": {"buffer_size": 10**7}}.get(name, {})
            try:
                make_config(cls, {name: value, **partner})
                accepted = True
            except HyperparameterError as exc:
                assert exc.field == name
                accepted = False
            assert accepted == expected == validator.is_valid({name: value, **partner}), (name, value)
            checked += 1
    assert checked >= 20


def test_constructing_a_config_checks_types_too() -> None:
    """Direct construction is validated like a request: a string is a named error, not a TypeError."""
    with pytest.raises(HyperparameterError, match="batch_size must be an integer") as caught:
        DQNConfig(batch_size="128")  # type: ignore[arg-type]
    assert caught.value.field == "batch_size"
    with pytest.raises(HyperparameterError) as sac_part:
        HybridConfig(tau=2.0)  # the SAC half is checked by SACConfig, under the same field name
    assert sac_part.value.field == "tau"
    with pytest.raises(ConfigError, match="unknown algorithm 'ppo'"):
        config_for("ppo", {})


def test_train_refuses_unknown_algorithm_and_bad_counts(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="unknown algorithm 'ppo'.*dqn"):
        train("ppo", catalog="paper-mini", episodes=1, seed=0, out_dir=tmp_path)
    with pytest.raises(ConfigError, match="episodes"):
        train("dqn", catalog="paper-mini", episodes=0, seed=0, out_dir=tmp_path)
    with pytest.raises(ConfigError, match="seed"):
        train("dqn", catalog="paper-mini", episodes=1, seed=-1, out_dir=tmp_path)


def test_checkpoint_is_atomic_and_round_trips(tmp_path: Path) -> None:
    rng = np.random.default_rng(11)
    rng.random(5)
    state = {"episode": 3, "array": np.arange(6, dtype=np.float32).reshape(2, 3), "rng": numpy_rng_state(rng),
             "net": {"w": torch.ones(2)}, "nested": [{"a": np.array([True, False])}], 4: "int key"}
    path = tmp_path / "ck" / "checkpoint.pt"
    save_checkpoint(path, state)
    assert [p.name for p in path.parent.iterdir()] == ["checkpoint.pt"], "no temp file left behind"
    back = load_checkpoint(path)
    assert back["episode"] == 3 and back[4] == "int key"
    assert np.array_equal(back["array"], state["array"]) and back["array"].dtype == np.float32
    assert np.array_equal(back["nested"][0]["a"], [True, False])
    other = np.random.default_rng(0)
    restore_numpy_rng(other, back["rng"])
    assert np.array_equal(other.random(4), rng.random(4))
    path.write_bytes(path.read_bytes()[:50])
    with pytest.raises(ConfigError, match="unreadable"):
        load_checkpoint(path)


def test_metrics_log_drops_lines_past_the_checkpoint_on_resume(tmp_path: Path) -> None:
    path = tmp_path / "metrics.jsonl"
    log = MetricsLog(path)
    for episode in range(1, 6):
        log.write({"episode": episode})
    log.close()
    with path.open("a") as handle:
        handle.write('{"episode": 6, "cut sho')
    log = MetricsLog(path, resume_from_episode=3)
    log.write({"episode": 4, "again": True})
    log.close()
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    assert [line["episode"] for line in lines] == [1, 2, 3, 4] and lines[-1]["again"]


def _artifact(tmp_path: Path, catalog: str = "paper-mini") -> Path:
    cat = load_catalog(catalog)
    meta = policy_metadata(algorithm="dqn", catalog=cat, hyperparameters={"hidden": [4]}, weights=Weights(),
                           seed=0, episodes=1, metrics={"success": 0.5}, command="armforge train dqn ...")
    sd = {"q_net": {"0.weight": torch.arange(6, dtype=torch.float32).reshape(2, 3), "0.bias": torch.zeros(2)}}
    return save_policy(tmp_path / "policy.pt", sd, meta)


def test_policy_artifact_loads_with_weights_only_and_verifies(tmp_path: Path) -> None:
    path = _artifact(tmp_path)
    raw = torch.load(path, weights_only=True)
    meta = json.loads(raw["metadata"])
    assert meta["algorithm"] == "dqn" and meta["catalog"] == "paper-mini" and meta["command"]
    assert meta["catalog_sha256"] == load_catalog("paper-mini").sha256 and len(meta["tensor_sha256"]) == 64
    assert meta["armforge_version"] and meta["hyperparameters"] == {"hidden": [4]}
    # where it trained: what a bit-for-bit reproduction has to match (torch's kernels round per instruction set)
    assert meta["trained_on"]["torch"] == torch.__version__
    assert meta["trained_on"]["cpu_capability"] == torch.backends.cpu.get_cpu_capability() and meta["trained_on"]["cpu"]
    artifact = load_policy(path)
    assert torch.equal(artifact.state_dicts["q_net"]["0.weight"], raw["state_dicts"]["q_net"]["0.weight"])
    assert len(artifact.sha256) == 64


def test_tampered_weights_are_refused(tmp_path: Path) -> None:
    path = _artifact(tmp_path)
    raw = torch.load(path, weights_only=True)
    raw["state_dicts"]["q_net"]["0.bias"][0] = 1e-3
    torch.save(raw, path)
    with pytest.raises(PolicyError, match="checksum"):
        load_policy(path)


def test_truncated_missing_and_foreign_files_are_refused(tmp_path: Path) -> None:
    path = _artifact(tmp_path)
    path.write_bytes(path.read_bytes()[:-200])
    with pytest.raises(PolicyError, match="truncated or corrupted"):
        load_policy(path)
    with pytest.raises(PolicyError, match="does not exist"):
        load_policy(tmp_path / "nope.pt")
    torch.save({"weights": torch.zeros(1)}, tmp_path / "other.pt")
    with pytest.raises(PolicyError, match="not a policy artifact"):
        load_policy(tmp_path / "other.pt")


def test_wrong_catalog_is_refused(tmp_path: Path) -> None:
    path = _artifact(tmp_path, "paper-mini")
    with pytest.raises(PolicyError, match="trained for catalog 'paper-mini'.*not catalog 'hebi-x'"):
        load_policy(path, catalog=load_catalog("hebi-x"))
    raw = torch.load(path, weights_only=True)
    meta = json.loads(raw["metadata"])
    meta["catalog_sha256"] = "0" * 64  # as if the built-in catalog changed since training
    raw["metadata"] = json.dumps(meta)
    torch.save(raw, path)
    with pytest.raises(PolicyError, match="trained for catalog"):
        load_policy(path)


# --- the training task stream (issue 14): its own seeded stream, the weights and tasks it mixes ----------


def test_training_task_stream_is_seeded_and_disjoint_from_the_evaluation_streams() -> None:
    from armforge.experiments.streams import STREAMS
    from armforge.rl.tasks import TrainingTasks, training_rng

    raw = {int(training_rng(seed).integers(0, 2**63)) for seed in range(10)}
    assert len(raw) == 10
    for stream in STREAMS.values():
        assert int(stream.rng().integers(0, 2**63)) not in raw
    for seed in range(10):  # gymnasium's env seeding (the goals a legacy run trained on)
        assert int(np.random.default_rng(seed).integers(0, 2**63)) not in raw
    a, b, c = TrainingTasks(3), TrainingTasks(3), TrainingTasks(4)
    first = [a.draw() for _ in range(50)]
    assert [(t.to_json(), w) for t, w in first] == [(t.to_json(), w) for t, w in (b.draw() for _ in range(50))]
    assert [t.to_json() for t, _ in first] != [c.draw()[0].to_json() for _ in range(50)]
    # the state round-trips (checkpoints): a restored stream continues where the saved one was
    state = a.state()
    ahead = [a.draw()[0].to_json() for _ in range(5)]
    b.load(state)
    assert [b.draw()[0].to_json() for _ in range(5)] == ahead


def test_training_mixes_weights_and_tasks_as_documented() -> None:
    from armforge.objective import DEFAULT_WEIGHTS, MAX_WEIGHT
    from armforge.rl.tasks import TrainingTasks, weight_features

    tasks = TrainingTasks(0)
    draws = [tasks.draw() for _ in range(4000)]
    weights = [w for _, w in draws]
    both_default = np.mean([w == DEFAULT_WEIGHTS for w in weights])
    zero_joints = np.mean([w.joints == 0.0 for w in weights])
    assert 0.24 < both_default < 0.32  # 0.25 + 0.75 * 0.2 * 0.2 (each weight at its default) = 0.28
    assert 0.1 < zero_joints < 0.2    # 0.75 * 0.2 = 0.15
    assert all(0.0 <= w.joints <= MAX_WEIGHT and 0.0 <= w.mass <= MAX_WEIGHT for w in weights)
    assert max(w.mass for w in weights) > 1.0 and 0.0 < min(w.mass for w in weights if w.mass > 0) < 0.01
    features = np.stack([weight_features(w) for w in weights])
    assert np.all(features >= -0.01) and np.all(features <= 1.01)
    multi = np.mean([len(t.goals) > 1 for t, _ in draws])
    axis = np.mean([t.goals[0].tool_axis is not None for t, _ in draws])
    payload = np.mean([t.payload_kg > 0 for t, _ in draws])
    assert 0.25 < multi < 0.35 and 0.25 < axis < 0.35 and 0.2 < payload < 0.3
    assert all(not t.obstacles and len(t.goals) <= 3 for t, _ in draws)
