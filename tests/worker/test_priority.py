"""WORKER_NICE: a worker lowers its CPU priority, and its session's autogroup only when it leads that session."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PROBE = ("import os; from worker.celery_app import lower_priority; lower_priority(7); "
         "group = open('/proc/self/autogroup').read().split()[-1] if os.path.exists('/proc/self/autogroup') else '-'; "
         "print(os.nice(0), group)")


def probe(*, new_session: bool) -> tuple[int, str]:
    out = subprocess.run([sys.executable, "-c", PROBE], cwd=ROOT, capture_output=True, text=True, check=True,
                         start_new_session=new_session, timeout=60).stdout.split()
    return int(out[0]), out[1]


def test_a_worker_leading_its_session_lowers_the_session_too() -> None:
    nice, group = probe(new_session=True)
    assert nice == 7
    if group == "-":
        pytest.skip("this kernel has no autogroup scheduling (/proc/self/autogroup)")
    assert group == "7"


def test_a_worker_inside_another_session_leaves_that_session_alone() -> None:
    if not os.path.exists("/proc/self/autogroup"):
        pytest.skip("this kernel has no autogroup scheduling (/proc/self/autogroup)")
    before = Path("/proc/self/autogroup").read_text()
    nice, group = probe(new_session=False)
    assert nice == 7
    assert Path("/proc/self/autogroup").read_text() == before
    assert group == before.split()[-1]
