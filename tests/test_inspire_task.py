"""End to end: the paper's bulb task with the real-hand backend against the emulated hand (issue 5)."""

from __future__ import annotations

import contextlib
import json
import re
import select
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from ksyn_runtime.procs import stop_process

ROOT = Path(__file__).resolve().parents[1]


@contextlib.contextmanager
def emulated_hand(*args: str) -> Iterator[str]:
    """`ksyn hand emulate ARGS` in a subprocess; yields its pseudo-terminal's path, stops it after."""
    emu = subprocess.Popen([sys.executable, "-m", "ksyn_runtime", "hand", "emulate", *args],
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        ready, _, _ = select.select([emu.stdout], [], [], 30.0)
        assert ready, "the emulator printed no PTY line within 30 s"
        yield emu.stdout.readline().split()[1]
    finally:
        stop_process(emu)


@pytest.mark.slow
def test_mount_bulb_with_inspire_hand_on_emulator(tmp_path: Path) -> None:
    """`ksyn run tasks/mount_bulb.yaml --set hand=inspire` succeeds on `ksyn hand emulate --object bulb`,
    the grasp stopping near the paper's 2.38 N current threshold."""
    task = ROOT / "tasks" / "mount_bulb.yaml"
    if not task.is_file():
        pytest.skip(f"{task} is absent")
    with emulated_hand("--object", "bulb") as port:
        run = subprocess.run([sys.executable, "-m", "ksyn_runtime", "run", str(task), "--set", "hand=inspire",
                              "--set", f"hand.port={port}", "--log-dir", str(tmp_path), "--json"],
                             capture_output=True, text=True, timeout=300, cwd=ROOT)
        result = json.loads(run.stdout.strip().splitlines()[-1])
        assert run.returncode == 0 and result["status"] == "SUCCESS", (result, run.stderr[-2000:])
        grasp = re.search(r"grasp bulb: grasped, grip force ([0-9.]+) N", run.stderr)
        assert grasp, run.stderr[-2000:]
        assert 1.5 < float(grasp.group(1)) < 4.0
