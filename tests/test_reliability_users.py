"""Issue 15: a second local user can neither read the events nor inject any,
whatever the umask and whether or not ``$XDG_RUNTIME_DIR`` is set.

The other user is uid 65534 (nobody), run with ``setpriv`` (the test needs
root for that; it skips, saying why, otherwise). It runs the system Python
with the standard library only: a ZeroMQ peer needs the socket file too, so
a refused ``connect`` / ``bind`` / ``unlink`` of the unix socket is exactly a
refused ZeroMQ connection.

Before the fix (b42809b) the fallback runtime directory was taken whoever
owned it, and an explicit ipc path under umask 000 gave a 0777 socket."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest
import zmq

from services import bus

SETPRIV = shutil.which("setpriv")
SYSTEM_PYTHON = "/usr/bin/python3"
OTHER = 65534

pytestmark = pytest.mark.skipif(
    os.getuid() != 0 or SETPRIV is None or not os.path.exists(SYSTEM_PYTHON),
    reason="needs root, setpriv and /usr/bin/python3 to act as a second local user",
)

ATTACK = r"""
import json, os, socket, sys
path = sys.argv[1]
out = {}
s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
try:
    s.connect(path)
    out["connect"] = "connected"
except OSError as e:
    out["connect"] = type(e).__name__
s.close()
try:
    os.unlink(path)
    out["unlink"] = "removed"
except OSError as e:
    out["unlink"] = type(e).__name__
s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
try:
    s.bind(path + ".evil")
    out["plant"] = "planted"
except OSError as e:
    out["plant"] = type(e).__name__
s.close()
print(json.dumps(out))
"""


def _as_other(code: str, *args: str) -> str:
    out = subprocess.run(
        [SETPRIV, f"--reuid={OTHER}", f"--regid={OTHER}", "--clear-groups",
         SYSTEM_PYTHON, "-c", code, *args],
        capture_output=True, text=True, timeout=60, env={"PATH": "/usr/bin:/bin"},
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    return out.stdout


@pytest.fixture
def shared_tmp(monkeypatch):
    """A world-writable (1777, like /tmp) base directory, as the fallback's parent."""
    base = Path(tempfile.mkdtemp(prefix="fmu-"))
    os.chmod(base, 0o1777)
    monkeypatch.delenv("FINGERMOUSE_RUNTIME_DIR", raising=False)
    monkeypatch.setattr(tempfile, "tempdir", str(base))
    yield base
    shutil.rmtree(base, ignore_errors=True)


@pytest.mark.parametrize("umask", [0o000, 0o022])
@pytest.mark.parametrize("xdg", [True, False], ids=["XDG_RUNTIME_DIR", "fallback"])
def test_another_user_can_neither_connect_nor_replace_the_events_socket(
    shared_tmp, monkeypatch, umask, xdg
):
    if xdg:
        run = shared_tmp / "run-user"
        run.mkdir(mode=0o700)
        monkeypatch.setenv("XDG_RUNTIME_DIR", str(run))
    else:
        monkeypatch.delenv("XDG_RUNTIME_DIR", raising=False)
    old = os.umask(umask)
    ctx = zmq.Context()
    pub = None
    try:
        endpoint = bus.default_endpoint("events")
        pub, _ = bus.make_event_publisher(ctx, endpoint)
        path = endpoint[len("ipc://") :]
        result = json.loads(_as_other(ATTACK, path))
        assert os.path.exists(path)
    finally:
        os.umask(old)
        if pub is not None:
            pub.close(linger=0)
        ctx.term()
    assert result == {"connect": "PermissionError", "unlink": "PermissionError",
                      "plant": "PermissionError"}  # fmt: skip


@pytest.mark.parametrize("mode", [0o777, 0o700])
def test_a_fallback_dir_created_first_by_another_user_is_refused(shared_tmp, monkeypatch, mode):
    monkeypatch.delenv("XDG_RUNTIME_DIR", raising=False)
    target = shared_tmp / f"fingermouse-{os.getuid()}"
    _as_other(f"import os; os.mkdir({str(target)!r}); os.chmod({str(target)!r}, {mode})")
    assert os.stat(target).st_uid == OTHER
    with pytest.raises(bus.BusError, match="belongs to uid 65534"):
        bus.default_endpoint("events")


def test_an_explicit_ipc_path_in_a_shared_dir_is_0600_under_umask_000(shared_tmp):
    endpoint = f"ipc://{shared_tmp}/events"
    old = os.umask(0)
    ctx = zmq.Context()
    pub = None
    try:
        pub, _ = bus.make_event_publisher(ctx, endpoint)
        result = json.loads(_as_other(ATTACK, str(shared_tmp / "events")))
    finally:
        os.umask(old)
        if pub is not None:
            pub.close(linger=0)
        ctx.term()
    # the socket is 0600: no connect; the directory is 1777 (sticky): no unlink
    assert result["connect"] == "PermissionError" and result["unlink"] == "PermissionError"
