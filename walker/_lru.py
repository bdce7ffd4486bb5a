"""A small thread-safe least-recently-used cache for the walker's precomputed banks,
optionally kept on disk between processes.

The model banks of posture recognition (:func:`walker.recognize.model_bank`)
and the local banks of the anchor search (:mod:`walker.hwta.anchors`) are
costly to build (hundreds of renders: about 1.2 s of CPU for one capture with
``model="auto"``) and reused by every capture with the same prior, direction
and settings. A long-running process (the walker service) meets many keys
over a day, so the caches keep only the ``maxsize`` most recently used
entries.

A cache made with ``disk=NAME`` also keeps its values in files (pickles,
zlib-compressed: a 24-pose model bank is 0.44 MB and loads in about 10 ms)
under ``<cache dir>/NAME/``, so that the next ``walker capture`` process loads
them instead of building them (as numba keeps its compiled kernels). The
cache directory is ``$WALKER_CACHE_DIR``, else ``$XDG_CACHE_HOME/fingermouse/walker``,
else ``~/.cache/fingermouse/walker``; ``WALKER_CACHE_DIR=off`` turns the
disk layer off. A file's name is a hash of the key's ``repr`` and of a
fingerprint of the code that builds the values (the source files of
:data:`BANK_SOURCES` for the banks, every source and data file of the
``walker`` package for any other name, and the numpy and OpenCV versions), so
that a changed program never reads an old value. Files are written atomically
(temporary file, then rename) with mode 0600 in a directory of mode 0700, and
read only from a directory and files owned by the user and writable by no one
else. At most :data:`DISK_ENTRIES` files are kept per cache (the least
recently used removed). A file that cannot be read or written is skipped: the
value is built as without the disk layer.
"""

from __future__ import annotations

import hashlib
import os
import pickle
import stat
import tempfile
import threading
import zlib
from collections import OrderedDict
from collections.abc import Callable, Hashable
from pathlib import Path
from typing import Any, Generic, TypeVar

__all__ = ["LRUCache", "DiskStore", "cache_dir", "code_fingerprint", "BANK_SOURCES", "DISK_ENTRIES"]

V = TypeVar("V")

#: Most files kept per disk cache (a compressed model bank is 0.4-0.9 MB).
DISK_ENTRIES = 32
#: ``WALKER_CACHE_DIR`` values that turn the disk layer off.
_OFF = frozenset({"off", "0", "none", "no", "false"})
#: Files (globs relative to the ``walker`` package) whose content the values of each
#: named disk cache depend on: the renderer, the body and gait models and their data,
#: the edge features and the bank builders. Other names: the whole package.
BANK_SOURCES: dict[str, tuple[str, ...]] = {
    "model_banks": (
        "_kernels/*.py",  # the forward kinematics and capsule outlines of body.py, render.py
        "body.py",
        "gait.py",
        "render.py",
        "data/**/*",
        "recognize/features.py",
        "recognize/geometry.py",
        "recognize/templates.py",
    ),
}
BANK_SOURCES["anchor_banks"] = (*BANK_SOURCES["model_banks"], "hwta/anchors.py")
_FINGERPRINT: dict[tuple[str, ...], str] = {}


def cache_dir() -> Path | None:
    """The walker's cache directory, or None when ``WALKER_CACHE_DIR=off``."""
    env = os.environ.get("WALKER_CACHE_DIR")
    if env is not None:
        return None if env.strip().lower() in _OFF or not env.strip() else Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "fingermouse" / "walker"


def code_fingerprint(sources: tuple[str, ...] = ("**/*",)) -> str:
    """Hash of the files of the ``walker`` package matching ``sources`` (globs; default
    every file) and of the numpy and OpenCV versions (computed once per process)."""
    if sources not in _FINGERPRINT:
        import cv2
        import numpy as np

        root = Path(__file__).resolve().parent
        h = hashlib.sha256(f"numpy {np.__version__} cv2 {cv2.__version__}".encode())
        paths = {p for pattern in sources for p in root.glob(pattern)}
        for path in sorted(paths):
            if "__pycache__" in path.relative_to(root).parts or not path.is_file():
                continue
            h.update(str(path.relative_to(root)).encode())
            h.update(path.read_bytes())
        _FINGERPRINT[sources] = h.hexdigest()
    return _FINGERPRINT[sources]


def _private_dir(path: Path) -> bool:
    """Create ``path`` (mode 0700) if needed; True if it is ours and no one else may write."""
    try:
        path.mkdir(mode=0o700, parents=True, exist_ok=True)
        st = path.stat()
    except OSError:
        return False
    return st.st_uid == os.getuid() and not st.st_mode & (stat.S_IWGRP | stat.S_IWOTH)


class DiskStore:
    """Pickled values in ``<cache_dir()>/<name>/``, keyed by ``repr(key)`` and the code.

    Parameters
    ----------
    name : str
        Sub-directory of this cache.
    entries : int
        Most files kept (least recently used removed).
    sources : tuple of str, optional
        Globs of the package files the values depend on; default
        ``BANK_SOURCES[name]``, else every file of the package.
    """

    def __init__(
        self, name: str, entries: int = DISK_ENTRIES, sources: tuple[str, ...] | None = None
    ) -> None:
        self.name = name
        self.entries = int(entries)
        self.sources = sources or BANK_SOURCES.get(name, ("**/*",))

    def _path(self, key: Hashable) -> Path | None:
        root = cache_dir()
        if root is None:
            return None
        folder = root / self.name
        if not _private_dir(root) or not _private_dir(folder):
            return None
        code = code_fingerprint(self.sources)
        digest = hashlib.sha256(f"{code}\n{key!r}".encode()).hexdigest()
        return folder / f"{digest[:40]}.pkl"

    def get(self, key: Hashable) -> Any | None:
        """The stored value, or None (absent, unreadable, or not safely ours)."""
        path = self._path(key)
        if path is None:
            return None
        try:
            with open(path, "rb") as fh:
                st = os.fstat(fh.fileno())
                if st.st_uid != os.getuid() or st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
                    return None
                value = pickle.loads(zlib.decompress(fh.read()))
        except (OSError, zlib.error, pickle.UnpicklingError, EOFError, AttributeError, ImportError):
            return None
        try:
            os.utime(path)  # recently used (for the pruning)
        except OSError:
            pass
        return value

    def put(self, key: Hashable, value: Any) -> None:
        """Store ``value`` (atomically); errors are ignored."""
        path = self._path(key)
        if path is None:
            return
        try:
            fd, tmp = tempfile.mkstemp(prefix=".tmp", dir=path.parent)
            try:
                with os.fdopen(fd, "wb") as fh:
                    fh.write(zlib.compress(pickle.dumps(value, pickle.HIGHEST_PROTOCOL), 1))
                os.replace(tmp, path)
            finally:
                if os.path.exists(tmp):
                    os.unlink(tmp)
            self._prune(path.parent)
        except OSError:
            return

    def _prune(self, folder: Path) -> None:
        files = sorted(folder.glob("*.pkl"), key=lambda p: p.stat().st_mtime)
        for old in files[: max(len(files) - self.entries, 0)]:
            old.unlink(missing_ok=True)


class LRUCache(Generic[V]):
    """Mapping of hashable keys to values, holding at most ``maxsize`` entries.

    Parameters
    ----------
    maxsize : int
        Largest number of entries (at least 1); the least recently used
        entry is dropped when a new one would exceed it.
    disk : str, optional
        Also keep the values on disk (:class:`DiskStore` of this name): a key
        missing in memory is looked up there, and :meth:`put` stores there
        too.

    Examples
    --------
    >>> cache = LRUCache[int](maxsize=2)
    >>> cache.get_or_build("a", lambda: 1), cache.get_or_build("b", lambda: 2)
    (1, 2)
    >>> _ = cache.get("a")  # "a" is now the most recently used
    >>> cache.put("c", 3)
    >>> sorted(cache.keys())
    ['a', 'c']
    """

    def __init__(self, maxsize: int, disk: str | None = None) -> None:
        if int(maxsize) < 1:
            raise ValueError(f"maxsize must be at least 1, got {maxsize}")
        self.maxsize = int(maxsize)
        self._data: OrderedDict[Hashable, V] = OrderedDict()
        self._lock = threading.Lock()
        self.disk = DiskStore(disk) if disk else None

    def __len__(self) -> int:
        return len(self._data)

    def __contains__(self, key: Hashable) -> bool:
        return key in self._data

    def keys(self) -> list[Hashable]:
        """The keys, least recently used first."""
        with self._lock:
            return list(self._data)

    def values(self) -> list[V]:
        """The values, least recently used first."""
        with self._lock:
            return list(self._data.values())

    def get(self, key: Hashable) -> V | None:
        """The value for ``key`` (now the most recently used), or None; from the
        disk (then kept in memory too) when it is not in memory."""
        with self._lock:
            value = self._data.get(key)
            if value is not None:
                self._data.move_to_end(key)
                return value
        if self.disk is not None:
            value = self.disk.get(key)
            if value is not None:
                self._remember(key, value)
        return value

    def _remember(self, key: Hashable, value: V) -> None:
        with self._lock:
            self._data[key] = value
            self._data.move_to_end(key)
            while len(self._data) > self.maxsize:
                self._data.popitem(last=False)

    def put(self, key: Hashable, value: V) -> None:
        """Store ``value``, dropping the least recently used entries beyond ``maxsize``
        (and write it to the disk store, if any)."""
        self._remember(key, value)
        if self.disk is not None:
            self.disk.put(key, value)

    def get_or_build(self, key: Hashable, build: Callable[[], V]) -> V:
        """The cached value, or ``build()`` stored under ``key``.

        ``build`` runs outside the lock: two threads asking for the same new
        key may both build it (the results are equal; one is kept).
        """
        value = self.get(key)
        if value is None:
            value = build()
            self.put(key, value)
        return value

    def clear(self) -> None:
        """Drop every entry."""
        with self._lock:
            self._data.clear()
