"""The crash tests' driver: a script run in a fresh interpreter, so that a segfault in compiled code
(exit -11 / 139) fails the test instead of killing pytest.

A driver defines ``guards()`` (bad-input calls by name -> what happened) and ``run(case)`` (one
case -> "ok" or the clean error's message); `DRIVER_LOOP`, appended to it, runs both and prints
one JSON line."""

import json
import subprocess
import sys

DRIVER_LOOP = r"""
out = {"guards": guards()}
for text in json.loads(sys.argv[1]):
    print("running", repr(text), flush=True)
    out[text] = run(text)
print(json.dumps(out))
"""


def run_driver(driver: str, cases, timeout_s: float, what: str) -> tuple[dict, dict]:
    """(each case's outcome, each guard's outcome) of ``driver`` on ``cases``; a non-zero exit
    fails with the last ``what`` started and the stderr tail."""
    proc = subprocess.run([sys.executable, "-c", driver + DRIVER_LOOP, json.dumps(list(cases))],
                          capture_output=True, text=True, timeout=timeout_s)
    assert proc.returncode == 0, (
        f"exit {proc.returncode} (a negative code is a signal: -11 is a segfault)\n"
        f"last {what} started: {proc.stdout.splitlines()[-1:]}\nstderr tail:\n{proc.stderr[-2000:]}"
    )
    outcome = json.loads(proc.stdout.splitlines()[-1])
    return outcome, outcome.pop("guards")
