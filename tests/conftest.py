"""The suite's exit guard: a test run ends, and leaves nothing running.

A CI run once printed its summary (all passed) and then never ended. Either
a process the tests started outlived them, holding the run's output pipe
open, or the test process itself could not exit (a non-daemon thread, an
``atexit`` handler that blocks). This guard makes both visible and bounded:

* every process the tests start inherits ``FINGERMOUSE_TEST_SESSION``; at the
  end of the session the guard names each one still alive and kills it;
* it names the non-daemon threads still running, with their stacks;
* if the test process has not exited ``EXIT_GRACE_S`` after the session
  ended, it prints every thread's stack and exits with the session's status.

Under pytest-xdist (the README's test command runs two workers) every worker
is a session with a mark of its own below the controller's; the controller
finds and kills the leftovers of all of them, and each worker bounds its own
exit.

What it reports is a bug in a test or in the code: the report says where.
"""

from __future__ import annotations

import faulthandler
import os
import signal
import sys
import threading
import time
import traceback
import uuid
from pathlib import Path

import pytest

MARK = "FINGERMOUSE_TEST_SESSION"
EXIT_GRACE_S = 60.0
# Under pytest-xdist each worker is a session of its own, marked below the
# controller's mark ("<controller>/<worker>"): a worker's guard sees only its
# own children, the controller's sees every worker's (a crashed worker's
# orphans included) but not the workers themselves, which carry its exact mark.
_WORKER = os.environ.get("PYTEST_XDIST_WORKER")
if _WORKER and os.environ.get(MARK):
    _session = f"{os.environ[MARK]}/{_WORKER}"
else:
    _session = f"{os.getpid()}-{uuid.uuid4().hex[:12]}"
os.environ[MARK] = _session  # set before any test (and so any child) runs
_exit_status = [0]


def _is_ours(environ: list[bytes]) -> bool:
    """A process started by this session's tests (for the controller of an
    xdist run: by any of its workers' tests)."""
    prefix = f"{MARK}=".encode()
    marks = [e[len(prefix) :].decode(errors="replace") for e in environ if e.startswith(prefix)]
    if not marks:
        return False
    if marks[0] == _session:
        # an xdist worker carries its controller's exact mark and is no leftover
        return not any(e.startswith(b"PYTEST_XDIST_WORKER=") for e in environ)
    return marks[0].startswith(_session + "/")


def _processes_of_this_session() -> list[tuple[int, str]]:
    """(pid, command line) of every live process carrying this session's mark."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            if not _is_ours((entry / "environ").read_bytes().split(b"\0")):
                continue
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:  # gone meanwhile, or not ours to read
            continue
        if state != "Z":
            found.append((int(entry.name), cmdline.strip()[:300]))
    return found


def _lingering_threads() -> list[threading.Thread]:
    main = threading.main_thread()
    return [t for t in threading.enumerate() if t is not main and t.is_alive() and not t.daemon]


def _stack(thread: threading.Thread) -> str:
    frame = sys._current_frames().get(thread.ident or -1)
    return "".join(traceback.format_stack(frame)) if frame is not None else "  (no frame)\n"


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    _exit_status[0] = int(exitstatus)
    lines = []
    # an xdist worker leaves its children to the controller, whose report is shown
    leftovers = [] if _WORKER else _processes_of_this_session()
    if leftovers:
        time.sleep(1.0)  # a child that is exiting by itself gets a moment
        leftovers = _processes_of_this_session()
    for pid, cmdline in leftovers:
        lines.append(f"process {pid} outlived the tests; killed: {cmdline}")
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    threads = _lingering_threads()
    for t in threads:
        t.join(5.0)
    for t in _lingering_threads():
        lines.append(f"non-daemon thread {t.name!r} still running; its stack:\n{_stack(t)}")
    if lines:
        reporter = session.config.pluginmanager.get_plugin("terminalreporter")
        if reporter is not None and not _WORKER:
            write = reporter.write_line
        else:  # an xdist worker's terminal output is not shown; its stderr is

            def write(line: str) -> None:
                sys.stderr.write(line + "\n")

        write("")
        write("tests/conftest.py exit guard: left behind by the tests:")
        for line in lines:
            write("  " + line)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config: pytest.Config) -> None:
    """Bounds the process's own exit (thread joins, atexit handlers)."""

    def watchdog() -> None:
        time.sleep(EXIT_GRACE_S)
        sys.stderr.write(
            f"\ntests/conftest.py exit guard: the test process had not exited {EXIT_GRACE_S:.0f} s"
            " after the session ended; every thread's stack:\n"
        )
        faulthandler.dump_traceback(all_threads=True)
        sys.stderr.flush()
        os._exit(_exit_status[0])

    threading.Thread(target=watchdog, name="exit-guard", daemon=True).start()
