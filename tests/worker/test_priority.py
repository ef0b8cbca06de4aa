"""WORKER_NICE: a worker lowers its CPU priority, and its session's autogroup only when it leads that session."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
# /proc/self/autogroup reads "/autogroup-N nice K" for a process in a session's autogroup, and is empty for one in
# the root group (a process whose session was never set up with setsid, as under some CI runners): "root" then.
PROBE = ("import os; from worker.celery_app import lower_priority; lower_priority(7); "
         "text = open('/proc/self/autogroup').read().split() if os.path.exists('/proc/self/autogroup') else ['-']; "
         "print(os.nice(0), text[-1] if text else 'root')")


def autogroup_nice(text: str) -> str:
    return text.split()[-1] if text.split() else "root"


def probe(*, new_session: bool) -> tuple[int, str]:
    done = subprocess.run([sys.executable, "-c", PROBE], cwd=ROOT, capture_output=True, text=True,
                          start_new_session=new_session, timeout=60)
    assert done.returncode == 0, done.stderr
    out = done.stdout.split()
    return int(out[0]), out[1]


# lower_priority only ever raises the nice value: a test run that is itself niced above 7 stays where it is.
EXPECTED_NICE = max(7, os.nice(0))


def test_a_worker_leading_its_session_lowers_the_session_too() -> None:
    nice, group = probe(new_session=True)
    assert nice == EXPECTED_NICE
    if group == "-":
        pytest.skip("this kernel has no autogroup scheduling (/proc/self/autogroup)")
    assert group == "7"


def test_a_worker_inside_another_session_leaves_that_session_alone() -> None:
    if not os.path.exists("/proc/self/autogroup"):
        pytest.skip("this kernel has no autogroup scheduling (/proc/self/autogroup)")
    before = Path("/proc/self/autogroup").read_text()
    nice, group = probe(new_session=False)
    assert nice == EXPECTED_NICE
    assert Path("/proc/self/autogroup").read_text() == before
    assert group == autogroup_nice(before)
