"""Pool workers die with their driver, SIGKILL included (issue 14, point 9)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

DRIVER = textwrap.dedent(
    """
    import os, time
    from fir_eval.executors import ProcessExecutor

    def sleepy(cell):
        open(os.path.join(os.environ["FIR_TEST_DIR"], f"worker-{os.getpid()}"), "w").close()
        time.sleep(600)
        return None, "slept"

    if __name__ == "__main__":
        ProcessExecutor(2, task=sleepy).run(iter(range(4)), lambda cell: None, lambda cell, outcome: None)
    """
)


def _children(pid: int) -> set[int]:
    """Every descendant of ``pid`` (from /proc)."""
    parents: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as handle:
                    parents[int(entry)] = int(handle.read().rpartition(")")[2].split()[1])
            except (OSError, ValueError, IndexError):
                continue
    found, frontier = set(), {pid}
    while frontier:
        frontier = {child for child, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return found


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as handle:
            return handle.read().rpartition(")")[2].split()[0] not in ("Z", "X")  # a zombie is dead
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGTERM])
def test_killing_the_driver_leaves_no_worker_behind(tmp_path: Path, how: int):
    script = tmp_path / "driver.py"
    script.write_text(DRIVER)
    driver = subprocess.Popen(
        [sys.executable, str(script)],
        env={**os.environ, "FIR_TEST_DIR": str(tmp_path)},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 120
        while len(list(tmp_path.glob("worker-*"))) < 2:
            assert driver.poll() is None, "the driver exited before its workers started"
            assert time.monotonic() < deadline, "the workers did not start within 120 s"
            time.sleep(0.2)
        workers = {int(path.name.removeprefix("worker-")) for path in tmp_path.glob("worker-*")}
        helpers = _children(driver.pid)  # the workers, and multiprocessing's resource tracker
        assert workers <= helpers
        driver.send_signal(how)
        driver.wait(timeout=30)
        deadline = time.monotonic() + 10
        while any(_alive(pid) for pid in helpers) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not [pid for pid in helpers if _alive(pid)], "processes outlived their driver"
    finally:
        if driver.poll() is None:
            driver.kill()
        for path in tmp_path.glob("worker-*"):
            try:
                os.kill(int(path.name.removeprefix("worker-")), signal.SIGKILL)
            except (ProcessLookupError, ValueError):
                pass
