"""Job processes live no longer than what started them, and stop with everything they started.

- Each job process leads its own process group (a new session), so a signal meant for the
  server's group (a service manager's SIGTERM) does not kill it mid-write: the server's
  shutdown stops it and requeues the job instead.
- On Linux it asks the kernel for SIGKILL when its parent dies (`PR_SET_PDEATHSIG`), so a
  server killed with -9 leaves no job running twice; a study's pool workers ask the same of
  the job process.
- Stopping a job signals its whole group: its pool workers end with it.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
import signal
import subprocess
import sys
import time

__all__ = ["die_with_parent", "stop_group"]

_PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int | None = None) -> None:
    """Be killed when the parent process dies (Linux; elsewhere nothing happens)."""
    if not sys.platform.startswith("linux"):
        return
    libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
    libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    # The parent may have died before the request was made: then go now.
    if parent_pid is not None and os.getppid() != parent_pid:
        os._exit(1)


def stop_group(process: subprocess.Popen[bytes], grace_s: float = 5.0) -> None:
    """SIGTERM the process's group (it leads one), then SIGKILL what is left after `grace_s`."""
    if process.poll() is not None:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(process.pid, signal.SIGKILL)  # pool workers it may have left
        return
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(process.pid, signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    while process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(process.pid, signal.SIGKILL)
    process.wait()
