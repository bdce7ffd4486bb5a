"""Helpers the process tests share (not a test module)."""

from pathlib import Path


def gone(pid: int) -> bool:
    """True when process ``pid`` has exited (or is a zombie of someone else)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return True
    return stat.rsplit(")", 1)[1].split()[0] not in "RSDT"
