"""Fuzz the OpenAPI schema against a real running server: generated requests, valid and not,
never get a 5xx, and every answer is documented (status, content type) and matches its schema."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

schemathesis = pytest.importorskip("schemathesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402  (hypothesis comes with schemathesis)
from schemathesis import checks as st_checks  # noqa: E402

from tests.integration.conftest import FAST, Server  # noqa: E402

pytestmark = [pytest.mark.production, pytest.mark.timeout(300)]

CHECKS = [
    st_checks.not_a_server_error,
    st_checks.status_code_conformance,
    st_checks.content_type_conformance,
    st_checks.response_schema_conformance,
]
EXAMPLES_PER_OPERATION = 50


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """SQLite, no embedded worker (submitted jobs just stay queued), the demo field present."""
    tmp: Path = tmp_path_factory.mktemp("fuzz")
    env = {**FAST, "DATABASE_URL": f"sqlite:///{tmp / 'fuzz.db'}", "FLOWROUTE_EMBEDDED_WORKER": "false", "FLOWROUTE_VIEWER": "false"}
    running = Server(env, tmp / "server.log")
    yield running.url
    running.terminate()


def test_no_5xx_and_every_answer_matches_the_schema(server: str) -> None:
    """Each operation in turn (the schemathesis pytest plugin does not load on this pytest), all failures reported."""
    api = schemathesis.openapi.from_url(f"{server}/openapi.json")
    failures: list[str] = []
    calls: dict[str, int] = {}
    operations = [result.ok() for result in api.get_all_operations()]
    # /readyz takes no input, and its documented 503 is the truth here: this server has no worker.
    operations = [op for op in operations if op.path != "/readyz"]
    assert len(operations) >= 12
    for operation in operations:

        @given(operation.as_strategy())
        @settings(
            max_examples=EXAMPLES_PER_OPERATION, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True, database=None
        )
        def fuzz(case: Any) -> None:
            calls[case.operation.label] = calls.get(case.operation.label, 0) + 1
            case.call_and_validate(checks=CHECKS, timeout=30)

        try:
            fuzz()
        except (Exception, BaseExceptionGroup) as exc:  # one operation's failure must not hide the others'
            failures.append(f"{operation.label}: {exc}")
    assert not failures, "\n\n".join(failures)
    assert len(calls) == len(operations) and sorted(calls.values())[1] >= 20, calls  # only /healthz has nothing to vary
