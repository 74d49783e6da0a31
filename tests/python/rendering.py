"""Runs a rendering script in a child process and reads its last line of JSON.

Why a child: Mesa's EGL loaded into a process before torch's dynamo crashed that process when
torch built its first optimizer (a segfault inside torch.optim.Adam, torch 2.15). The package now
orders them (``pushbench.env.prepare_gl``, pinned by test_pixels.py's SB3 test), but a test that
loads EGL still runs apart, so the pytest process the SB3 tests share never depends on it. A script that cannot make a GL context prints ``{"error": …}``: then the test
FAILS, unless PUSHBENCH_ALLOW_NO_EGL=1 turns it into a skip (a missing renderer must be a
decision, not an accident).
"""

import json
import os
import subprocess
import sys

import pytest


def run_rendering_child(script: str, *args: str, timeout: int = 300) -> dict:
    """``script`` run by this interpreter with ``args``; its last stdout line as JSON."""
    result = subprocess.run([sys.executable, "-c", script, *args], capture_output=True, text=True, timeout=timeout)
    assert result.returncode == 0, result.stderr[-4000:]
    status = json.loads(result.stdout.strip().splitlines()[-1])
    if "error" in status:
        if os.environ.get("PUSHBENCH_ALLOW_NO_EGL") == "1":
            pytest.skip(f"no EGL (PUSHBENCH_ALLOW_NO_EGL=1): {status['error']}")
        pytest.fail(f"rendering failed: {status['error']} (install Mesa's EGL, or set PUSHBENCH_ALLOW_NO_EGL=1 to skip)")
    return status
