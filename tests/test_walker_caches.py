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
