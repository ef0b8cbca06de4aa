"""Property-based fuzzing of the whole API with Schemathesis, against the app's own OpenAPI schema.

Every operation in the schema gets generated valid (positive) and invalid (negative) requests:
bodies, path parameters, queries and headers. The stateful test follows the declared OpenAPI links
(POST /designs -> GET /designs/{id}, its URDF and pictures; POST /training-jobs -> GET and cancel).
Checks (Schemathesis's defaults): no 5xx; status code, content type, headers and body conform to
what the schema declares; invalid data is rejected and valid data accepted. Examples are bounded and
derandomized so the file takes about a minute on two cores and fails the same way twice.

The operations are read from the live schema inside the test (schemathesis' pytest fixture loader
does not work with pytest 9), so an operation added later is fuzzed without touching this file.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Iterator
from typing import Any

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.errors import Unsatisfiable
from schemathesis import GenerationMode
from schemathesis.checks import ignored_auth, not_a_server_error
from schemathesis.core.failures import FailureGroup
from sqlalchemy import delete, insert, select

from app.core.config import Settings
from app.core.db import dispose_engines, session_scope
from app.models import Base
from app.services.designs import MAX_ID, encode_cursor
from armforge.errors import TaskError
from armforge.rl.configs import CONFIGS, RELATED_FIELDS, HyperparameterError, make_config
from armforge.task import Task
from tests.reliability.conftest import SeededApp, seeded

EXAMPLES = {GenerationMode.POSITIVE: 150, GenerationMode.NEGATIVE: 75}
"""Examples per operation and mode (about 16 operations)."""

KNOWN_POLICY_REFS = ["fuzz-dqn", "fuzz-dqn@1", "fuzz-dqn:default"]
"""References to what tests/reliability/conftest.py registers."""

FUZZ_SETTINGS = {"deadline": None, "derandomize": True, "database": None,
                 "suppress_health_check": list(HealthCheck)}


def use_real_references(case: schemathesis.Case, last_id: int, policy: str) -> None:
    """Swap in real values where validity depends on the database rather than the schema.

    A cursor is a token the API issued; a policy reference (or the list's policy filter) names a
    registered policy; an alias
    points at an existing version; hyperparameters obey the rules relating two of them. Valid
    (positive) requests carry real ones; negative mode still sends garbage for each.
    """
    if case.query and "cursor" in case.query:
        case.query["cursor"] = encode_cursor(last_id)
    if case.query and "policy" in case.query:  # a filter by a registered policy name
        case.query["policy"] = policy.partition("@")[0].partition(":")[0]
    if isinstance(case.body, dict) and isinstance(case.body.get("policy"), str):
        case.body["policy"] = policy
    if isinstance(case.body, dict) and case.operation.path.endswith("/aliases/{alias}"):
        case.body["version"] = 1
    if isinstance(case.body, dict) and isinstance(case.body.get("hyperparameters"), dict):
        satisfy_related_rules(case.body)
    if isinstance(case.body, dict) and isinstance(case.body.get("task"), dict):
        satisfy_task_rules(case.body["task"])


def _unit(values: list[float], fallback: list[float]) -> list[float]:
    """`values` scaled to length 1, or `fallback` where that fails (a zero vector, squares that underflow)."""
    length = math.sqrt(sum(v * v for v in values))
    unit = [v / length for v in values] if length > 1e-6 else fallback
    return unit if abs(math.sqrt(sum(v * v for v in unit)) - 1.0) < 1e-6 else fallback


def satisfy_task_rules(task: dict[str, Any]) -> None:
    """The schema states a task's shapes, types and bounds, not the rules the core checks on values
    (a unit tool axis or quaternion, a tolerance only beside its requirement, an axis or an
    orientation but not both, no obstacle over the base or around a goal): fix each as a client
    would (normalise, drop the offending part). Any other refusal of a schema-valid task stays."""
    for goal in task.get("goals") or []:
        if not isinstance(goal, dict):  # a bare [x, y, z]: a position only
            continue
        if "tool_axis" in goal and "orientation" in goal:
            del goal["orientation"]
        for requirement, tolerance, fallback in (("tool_axis", "axis_tolerance_deg", [0.0, 0.0, -1.0]),
                                                 ("orientation", "orientation_tolerance_deg", [0.0, 0.0, 0.0, 1.0])):
            if requirement in goal:
                goal[requirement] = _unit(goal[requirement], fallback)
            else:
                goal.pop(tolerance, None)
    if task.get("obstacles"):
        try:
            Task.parse(task)
        except TaskError as exc:
            if "obstacles[" in str(exc):
                task["obstacles"] = []


def satisfy_related_rules(body: dict[str, Any]) -> None:
    """The schema states each hyperparameter's type and bounds, not the rules that relate two of them
    (armforge.rl.configs.RELATED_FIELDS): drop a pair such a rule refuses, as a client would fix it.
    Any other refusal of a schema-valid value stays, for the check to report."""
    cls = CONFIGS.get(str(body.get("algorithm")))
    hyperparameters = body["hyperparameters"]
    while cls is not None:
        try:
            make_config(cls, hyperparameters)
            return
        except HyperparameterError as exc:
            pair = next((p for p in RELATED_FIELDS[cls] if p[0] == exc.field), None)
            if pair is None:
                return
            for name in pair:
                hyperparameters.pop(name, None)


@pytest.fixture(scope="module")
def api_schema(seeded_app: SeededApp) -> schemathesis.BaseSchema:
    return schemathesis.openapi.from_asgi("/openapi.json", seeded_app.app)


def operations(api_schema: schemathesis.BaseSchema) -> list[schemathesis.APIOperation]:
    found = [result.ok() for result in api_schema.get_all_operations()]
    assert len(found) >= 16, [op.label for op in found]
    return found


@pytest.mark.parametrize("mode", list(EXAMPLES), ids=str)
@pytest.mark.slow
def test_every_operation_conforms_to_its_schema(api_schema: schemathesis.BaseSchema, seeded_app: SeededApp,
                                                mode: GenerationMode) -> None:
    fuzz_operations(api_schema, seeded_app, mode, EXAMPLES[mode])


@pytest.mark.integration
def test_every_operation_conforms_on_postgresql(seeded_pg_app: SeededApp) -> None:
    """Fewer examples, both modes: PostgreSQL's 32-bit integer columns once turned a large id into a 500."""
    pg_schema = schemathesis.openapi.from_asgi("/openapi.json", seeded_pg_app.app)
    for mode in EXAMPLES:
        fuzz_operations(pg_schema, seeded_pg_app, mode, EXAMPLES[mode] // 3)


def fuzz_operations(api_schema: schemathesis.BaseSchema, seeded_app: SeededApp, mode: GenerationMode,
                    examples: int) -> None:
    """Fuzz every operation in the schema; fail listing each operation's distinct failures."""
    # A valid key on every request so the authorised paths get fuzzed past the 401 (refusals of missing
    # and wrong keys have their own test, tests/reliability/test_security.py).
    headers = {"X-API-Key": seeded_app.api_key}
    failures: dict[str, str] = {}
    fuzzed: list[str] = []
    for operation in operations(api_schema):

        @given(case=operation.as_strategy(generation_mode=mode), last_id=st.integers(1, MAX_ID),
               policy=st.sampled_from(KNOWN_POLICY_REFS))
        @settings(max_examples=examples, **FUZZ_SETTINGS)  # type: ignore[arg-type]
        def fuzz(case: schemathesis.Case, last_id: int, policy: str) -> None:
            if mode.is_positive:
                use_real_references(case, last_id, policy)
            # ignored_auth is left out: the valid key sent here would mask its probe. Missing and wrong
            # keys are refused for every operation in tests/reliability/test_security.py.
            case.call_and_validate(headers=headers, excluded_checks=[ignored_auth])

        try:
            fuzz()
            fuzzed.append(operation.label)
        except Unsatisfiable:  # nothing to make invalid (no parameters, no body): GET /healthz, ...
            assert not mode.is_positive, operation.label
        except FailureGroup as exc:
            failures[operation.label] = str(exc)[:3000]
    assert not failures, "\n\n".join(f"{label}:\n{text}" for label, text in failures.items())
    assert len(fuzzed) >= (16 if mode.is_positive else 10), fuzzed


@pytest.fixture(scope="module")
def limited_app(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SeededApp]:
    """The seeded API with a tight rate limit and backlog cap, so anonymous fuzzing meets both."""
    yield seeded(tmp_path_factory.mktemp("fuzz-limited") / "var", rate_limit_per_s=2.0, rate_limit_burst=5,
                 max_backlog=4)
    dispose_engines()


@pytest.mark.slow
def test_open_operations_conform_under_their_rate_limit_and_backlog_cap(limited_app: SeededApp) -> None:
    """The operations open to everyone, fuzzed without a key against a tight limit: every answer conforms
    (the 429s and the 503s of a full backlog included, problem+json with Retry-After as declared), and
    the only 5xx is that documented 503."""
    from tests.reliability.test_security import OPEN_MUTATIONS

    api_schema = schemathesis.openapi.from_asgi("/openapi.json", limited_app.app)
    statuses: list[int] = []
    failures: dict[str, str] = {}

    def fuzz_open(operation: schemathesis.APIOperation, mode: GenerationMode) -> None:
        @given(case=operation.as_strategy(generation_mode=mode), policy=st.sampled_from(KNOWN_POLICY_REFS))
        @settings(max_examples=60, **FUZZ_SETTINGS)  # type: ignore[arg-type]
        def fuzz(case: schemathesis.Case, policy: str) -> None:
            if mode.is_positive:
                use_real_references(case, 1, policy)
            response = case.call()
            statuses.append(response.status_code)
            if response.status_code >= 500:
                assert response.status_code == 503 and "queue is full" in response.json()["detail"], response.text
            # not_a_server_error would count the documented 503; it is checked just above instead.
            case.validate_response(response, excluded_checks=[ignored_auth, not_a_server_error])

        fuzz()

    for operation in operations(api_schema):
        if f"{operation.method.upper()} {operation.path}" not in OPEN_MUTATIONS:
            continue
        for mode in EXAMPLES:
            try:
                fuzz_open(operation, mode)
            except FailureGroup as exc:
                failures[f"{operation.label} [{mode}]"] = str(exc)[:3000]
    assert not failures, "\n\n".join(f"{label}:\n{text}" for label, text in failures.items())
    assert 429 in statuses and 503 in statuses and 202 in statuses, sorted(set(statuses))


class DatabaseSnapshot:
    """Every row of every table at one moment, put back on `restore` (the same ids, so SQLite hands out
    the same new ids again)."""

    def __init__(self, app_settings: Settings) -> None:
        self.settings = app_settings
        with session_scope(app_settings) as session:
            self.rows = {table.name: [dict(row._mapping) for row in session.execute(select(table))]
                         for table in Base.metadata.sorted_tables}

    def restore(self) -> None:
        with session_scope(self.settings) as session:
            for table in reversed(Base.metadata.sorted_tables):  # children before the rows they refer to
                session.execute(delete(table))
            for table in Base.metadata.sorted_tables:
                if self.rows[table.name]:
                    session.execute(insert(table), self.rows[table.name])


def run_state_machine(api_schema: schemathesis.BaseSchema, app: SeededApp, scenarios: int) -> list[tuple[str, int]]:
    """Run Schemathesis's link-following state machine; returns (operation, status) for every call.

    Each scenario starts from the database as it was when the run began. Hypothesis replays and extends
    earlier scenarios' choices and requires the same choices to draw the same way; the machine's draws
    depend on the answers (a 202 adds to the bundle its links draw from), and an answer depended on what
    earlier scenarios had left behind: a random job id cancelled once is 409 the next time, so a replayed
    scenario drew from a smaller bundle and Hypothesis raised FlakyStrategyDefinition ("Inconsistent data
    generation"; every time with 200 scenarios of the training slice before the snapshot was restored).
    """
    calls: list[tuple[str, int]] = []
    snapshot = DatabaseSnapshot(app.settings)
    api_key = app.api_key

    class Machine(api_schema.as_state_machine()):  # type: ignore[misc]
        def setup(self) -> None:
            snapshot.restore()

        def before_call(self, case: schemathesis.Case) -> None:
            if case.meta is None or case.meta.generation.mode.is_positive:
                digest = int(hashlib.sha256(repr(case.body).encode()).hexdigest(), 16)
                use_real_references(case, 1 + digest % 1000, KNOWN_POLICY_REFS[digest % len(KNOWN_POLICY_REFS)])

        def get_call_kwargs(self, case: schemathesis.Case) -> dict[str, object]:
            return {"headers": {"X-API-Key": api_key}}

        def after_call(self, response: object, case: schemathesis.Case) -> None:
            super().after_call(response, case)
            calls.append((case.operation.label, getattr(response, "status_code", 0)))

        def validate_response(self, response: object, case: schemathesis.Case,
                              additional_checks: object = None, **kwargs: object) -> None:
            case.validate_response(response, excluded_checks=[ignored_auth], transport_kwargs=kwargs or None)

    Machine.run(settings=settings(max_examples=scenarios, stateful_step_count=6,  # type: ignore[arg-type]
                                  **FUZZ_SETTINGS))
    return calls


@pytest.mark.slow
def test_submit_then_poll_links_conform(api_schema: schemathesis.BaseSchema, seeded_app: SeededApp) -> None:
    assert api_schema.statistic.transitions.total >= 7, "the submit -> poll links are not in the OpenAPI schema"
    calls = run_state_machine(api_schema, seeded_app, scenarios=60)
    # The links were followed: a design submitted, then read back by its new id.
    assert ("POST /designs", 202) in calls and ("GET /designs/{design_id}", 200) in calls, sorted(set(calls))
    # Schemathesis starts from POST /training-jobs only when no likelier root exists (it takes
    # policy_name for a reference to a resource nothing produces), so that slice runs on its own.
    slice_ = api_schema.include(path_regex="^/training-jobs").exclude(method="GET", path="/training-jobs")
    training = run_state_machine(slice_, seeded_app, scenarios=30)
    for step in (("POST /training-jobs", 202), ("GET /training-jobs/{job_id}", 200),
                 ("POST /training-jobs/{job_id}/cancel", 202)):
        assert step in training, sorted(set(training))
