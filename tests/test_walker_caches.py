"""The walker's bank caches stay bounded (a long-running walker service meets many keys)."""

import threading

import pytest

from walker._lru import LRUCache
from walker.body import WINTER
from walker.gait import WalkingModel
from walker.hwta import anchors
from walker.recognize import CanonicalFrame, model_bank, templates


def test_lru_keeps_the_most_recently_used():
    cache = LRUCache[int](maxsize=3)
    for k in range(5):
        cache.put(k, k * 10)
    assert len(cache) == 3 and cache.keys() == [2, 3, 4]
    assert cache.get(2) == 20  # now the most recent
    cache.put(5, 50)
    assert cache.keys() == [4, 2, 5]
    assert cache.get(3) is None
    built = []
    assert cache.get_or_build(4, lambda: built.append(1) or -1) == 40 and not built
    assert cache.get_or_build(6, lambda: 60) == 60 and len(cache) == 3
    cache.clear()
    assert len(cache) == 0
    with pytest.raises(ValueError):
        LRUCache(0)


def test_lru_under_threads_stays_bounded():
    cache = LRUCache[int](maxsize=8)

    def work(offset):
        for k in range(500):
            cache.get_or_build((offset, k % 40), lambda k=k: k)
            assert len(cache) <= 8

    threads = [threading.Thread(target=work, args=(t,)) for t in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(cache) == 8


def _small_bank(height):
    return model_bank("cgm23", 1, n_poses=4, scales=(1.0,), canonical_height=height, margin=2)


def test_model_bank_cache_is_bounded():
    templates._BANK_CACHE.clear()
    size = templates.BANK_CACHE_SIZE
    first = _small_bank(24.0)
    assert _small_bank(24.0) is first
    for k in range(size + 5):
        _small_bank(25.0 + k)
        assert len(templates._BANK_CACHE) <= size
    assert len(templates._BANK_CACHE) == size
    # the first bank was dropped: asked again, it is built anew (and equal)
    again = _small_bank(24.0)
    assert again is not first and (again.dist == first.dist).all()
    templates._BANK_CACHE.clear()


def test_anchor_local_bank_cache_is_bounded():
    anchors._LOCAL_BANKS.clear()
    size = anchors.LOCAL_BANK_CACHE_SIZE
    wm = WalkingModel.load("cgm23")
    geo = CanonicalFrame.for_height(24.0, 2)
    st = anchors.AnchorSettings(pose_step=0.05, pose_span=0.05)
    args = (wm, 1)
    first = anchors._local_bank(*args, 0.0, geo, st, WINTER)
    assert anchors._local_bank(*args, 0.0, geo, st, WINTER) is first
    for k in range(size + 5):
        anchors._local_bank(*args, 0.01 * (k + 1), geo, st, WINTER)
        assert len(anchors._LOCAL_BANKS) <= size
    assert len(anchors._LOCAL_BANKS) == size
    assert anchors._local_bank(*args, 0.0, geo, st, WINTER) is not first
    anchors._LOCAL_BANKS.clear()


# --------------------------------------------------------------------------- the disk layer


@pytest.fixture
def cache_root(tmp_path, monkeypatch):
    root = tmp_path / "walker_cache"
    monkeypatch.setenv("WALKER_CACHE_DIR", str(root))
    return root


def test_disk_layer_keeps_values_between_caches(cache_root):
    import numpy as np

    first = LRUCache[dict](maxsize=2, disk="unit")
    value = {"a": np.arange(5.0)}
    first.put(("k", 1.5), value)
    files = list((cache_root / "unit").glob("*.pkl"))
    assert len(files) == 1 and files[0].stat().st_mode & 0o777 == 0o600
    assert (cache_root / "unit").stat().st_mode & 0o777 == 0o700
    # another process' cache (a new object): read from the disk, then from memory
    second = LRUCache[dict](maxsize=2, disk="unit")
    got = second.get(("k", 1.5))
    assert got is not None and np.array_equal(got["a"], value["a"]) and ("k", 1.5) in second
    assert second.get(("k", 2.5)) is None
    built = []
    assert second.get_or_build(("k", 1.5), lambda: built.append(1) or {}) is got and not built


def test_disk_layer_misses_when_the_code_changes(cache_root, monkeypatch):
    import walker._lru as lru

    LRUCache[int](maxsize=2, disk="unit").put("k", 7)
    assert LRUCache[int](maxsize=2, disk="unit").get("k") == 7
    monkeypatch.setattr(lru, "_FINGERPRINT", {("**/*",): "another program"})
    assert LRUCache[int](maxsize=2, disk="unit").get("k") is None


def test_disk_layer_can_be_turned_off_and_refuses_open_directories(cache_root, monkeypatch):
    import walker._lru as lru

    cache = LRUCache[int](maxsize=2, disk="unit")
    cache.put("k", 7)
    cache_root.joinpath("unit").chmod(0o777)  # writable by others: never read from
    assert LRUCache[int](maxsize=2, disk="unit").get("k") is None
    cache_root.joinpath("unit").chmod(0o700)
    assert LRUCache[int](maxsize=2, disk="unit").get("k") == 7
    monkeypatch.setenv("WALKER_CACHE_DIR", "off")
    assert lru.cache_dir() is None
    assert LRUCache[int](maxsize=2, disk="unit").get("k") is None
    # a corrupt file is a miss
    monkeypatch.setenv("WALKER_CACHE_DIR", str(cache_root))
    for f in cache_root.joinpath("unit").glob("*.pkl"):
        f.write_bytes(b"not a pickle")
    assert LRUCache[int](maxsize=2, disk="unit").get("k") is None


def test_disk_layer_is_bounded(cache_root):
    from walker._lru import DiskStore

    store = DiskStore("unit", entries=3)
    for k in range(6):
        store.put(k, k)
    assert len(list(cache_root.joinpath("unit").glob("*.pkl"))) == 3
    assert store.get(5) == 5


def test_model_bank_from_disk_equals_the_built_one(cache_root):
    templates._BANK_CACHE.clear()
    built = _small_bank(24.0)
    templates._BANK_CACHE.clear()  # as in a new process
    loaded = _small_bank(24.0)
    assert loaded is not built
    for name in ("dist", "phase", "labels", "edge_x", "edge_y", "edge_o", "offsets", "reach"):
        assert (getattr(loaded, name) == getattr(built, name)).all()
    assert loaded.geometry == built.geometry and loaded.model_name == built.model_name
    templates._BANK_CACHE.clear()
