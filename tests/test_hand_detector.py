"""fingermouse.hand_detector: MediaPipe's lite hand models in OpenCV's DNN.

The decoding is checked on planted raw outputs; the whole pipeline against
MediaPipe's own graph on the same crops of real clips
(tools/reference/hand_crops.jsonl, made once by tools/mediapipe_reference.py;
those tests are skipped where ../shared/data is absent).
"""

import functools
import hashlib
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from fingermouse import hand_detector as hd

ROOT = Path(__file__).resolve().parents[1]
FOOTAGE = ROOT.parent / "shared" / "data" / "footage"
CROPS = ROOT / "tools" / "reference" / "hand_crops.jsonl"
CLIPS = {
    "cam0_test": "finger/handpose3d_stereo/cam0_test.mp4",
    "cam1_test": "finger/handpose3d_stereo/cam1_test.mp4",
    "asl_hand": "finger/tfjs_asl_hand/asl_hand.25fps.mp4",
    "hand_landmarker_test_video": "finger/mediapipe_samples_hand/hand_landmarker_test_video.mp4",
}


def test_models_ship_with_licence_and_notice():
    for name in ("palm_detection_lite.tflite", "hand_landmark_lite.tflite", "LICENSE", "NOTICE"):
        assert (hd.MODEL_DIR / name).is_file(), name
    notice = (hd.MODEL_DIR / "NOTICE").read_text()
    for model in (hd.PALM_MODEL, hd.LANDMARK_MODEL):
        digest = hashlib.sha256(model.read_bytes()).hexdigest()
        assert digest in notice
    assert "Apache License" in (hd.MODEL_DIR / "LICENSE").read_text()
    assert hd.available()


def test_networks_have_the_documented_shapes():
    palm, lm = hd._nets()
    boxes, scores = palm.run(np.zeros((192, 192, 3), np.float32)).values()
    assert boxes.shape == (1, 2016, 18) and scores.shape == (1, 2016, 1)
    outs = lm.run(np.zeros((224, 224, 3), np.float32))
    assert list(outs) == ["Identity", "Identity_1", "Identity_2", "Identity_3"]
    assert [o.shape for o in outs.values()] == [(1, 63), (1, 1), (1, 1), (1, 63)]


def test_anchors():
    a = hd.palm_anchors()
    assert a.shape == (2016, 2)
    # 24 x 24 cells x 2 anchors at stride 8, then 12 x 12 x 6 at stride 16
    assert np.allclose(a[0], [0.5 / 24, 0.5 / 24]) and np.allclose(a[1], a[0])
    assert np.allclose(a[2], [1.5 / 24, 0.5 / 24])
    assert np.allclose(a[1152], [0.5 / 12, 0.5 / 12]) and np.allclose(a[1157], a[1152])
    assert np.allclose(a[-1], [11.5 / 12, 11.5 / 12])


def test_decode_planted_palms_with_weighted_nms():
    raw = np.zeros((2016, 18))
    logits = np.full(2016, -20.0)
    a = hd.palm_anchors()
    # two overlapping detections around anchor 1200 (scores 0.9 and 0.6),
    # one apart at anchor 100
    k, j, far = 1200, 1201, 100
    raw[k, :4] = [9.6, -4.8, 48.0, 38.4]  # pixels of the 192 input
    raw[j, :4] = [9.6 + 1.92, -4.8, 48.0, 38.4]
    raw[far, :4] = [0.0, 0.0, 20.0, 20.0]
    raw[k, 4:] = np.tile([19.2, 0.0], 7)
    raw[j, 4:] = np.tile([19.2, 0.0], 7)
    logits[k], logits[j], logits[far] = np.log(9.0), np.log(1.5), 0.0  # 0.9, 0.6, 0.5
    out = hd.decode_palms(raw, logits, min_score=0.55)
    assert len(out) == 1
    score, box, kps = out[0]
    assert score == pytest.approx(0.9)
    cx = a[k, 0] + 0.05 + 0.01 * 0.6 / 1.5  # score-weighted mean of the two centres
    assert box[0] + box[2] / 2 == pytest.approx(cx)
    assert box[1] + box[3] / 2 == pytest.approx(a[k, 1] - 0.025)
    assert box[2:] == pytest.approx([0.25, 0.2])
    assert kps[3] == pytest.approx([a[k, 0] + 0.1, a[k, 1]])
    # the one apart survives at a lower threshold
    out = hd.decode_palms(raw, logits, min_score=0.5)
    assert [round(s, 2) for s, _, _ in out] == [0.9, 0.5]


def test_rect_from_an_upright_and_a_sideways_palm():
    # upright: wrist below the middle MCP, the rectangle moves up by half the box height
    palm = hd.Palm(0.9, np.array([100.0, 200.0, 40.0, 60.0]), np.zeros((7, 2)))
    palm.keypoints[0] = [120, 250]
    palm.keypoints[2] = [120, 210]
    r = hd.rect_from_palm(palm)
    assert r.rotation == pytest.approx(0.0)
    assert (r.x, r.y) == pytest.approx((120.0, 230.0 - 30.0))
    assert r.width == pytest.approx(60 * 2.6) and r.height == r.width
    # fingers pointing right (wrist left of the middle MCP): turned by +90 degrees
    palm.keypoints[0] = [100, 230]
    palm.keypoints[2] = [140, 230]
    r = hd.rect_from_palm(palm)
    assert r.rotation == pytest.approx(np.pi / 2)
    assert (r.x, r.y) == pytest.approx((120.0 + 30.0, 230.0))


def _landmarks(pointing: bool) -> np.ndarray:
    """A right-pointing hand: wrist at the left, index along +x, the other
    fingers curled below it (y down), so the palm side is +y."""
    lm = np.zeros((21, 3))
    lm[0] = [0, 20, 0]
    lm[9] = [60, 25, 0]
    if pointing:
        lm[5:9, :2] = [[60, 0], [90, 0], [108, 0], [123, 0]]
    else:  # curled into the palm like the others
        lm[5:9, :2] = [[60, 0], [82, 22], [72, 36], [60, 32]]
    for f in (10, 14, 18):
        lm[f : f + 3, :2] = [[75, 40], [70, 50], [62, 45]]
    lm[1:5, :2] = [[10, 10], [20, 0], [30, -5], [40, -8]]
    lm[13], lm[17] = [58, 35, 0], [55, 45, 0]
    return lm


def test_finger_from_landmarks():
    det = hd.finger_from_landmarks(_landmarks(True), presence=0.99)
    assert det.points[:3] == pytest.approx(np.array([[60, 0], [90, 0], [108, 0]]))
    assert det.points[3] == pytest.approx([123 + 0.15 * 15, 0])
    # the curled fingers below (+y): palm side +y = flex_sign * (-dy, dx) = flex_sign * (0, 1)
    assert det.flex_sign == 1
    assert det.score > 0.9
    init = det.to_init()
    assert set(init) == {"mcp", "pip", "dip", "tip", "flex_sign"}
    mirrored = _landmarks(True) * [1, -1, 1]
    assert hd.finger_from_landmarks(mirrored).flex_sign == -1
    # a curled index is no pointing finger
    assert hd.finger_from_landmarks(_landmarks(False), 0.99).score < 0.3


def test_no_hand_in_a_blank_frame():
    assert hd.find_finger(np.full((240, 320, 3), 127, np.uint8)) is None
    with pytest.raises(ValueError):
        hd.find_finger(np.zeros((10, 10), np.uint8))


def _crops():
    if not CROPS.is_file():
        return []
    return [json.loads(line) for line in CROPS.read_text().splitlines()[1:]]


@functools.cache
def _frames(clip: str) -> dict[int, np.ndarray]:
    """The frames of ``clip`` that the crops use (one decoding pass per clip)."""
    wanted = {r["frame"] for r in _crops() if r["clip"] == clip}
    out = {}
    cap = cv2.VideoCapture(str(FOOTAGE / CLIPS[clip]))
    try:
        for i in range(max(wanted) + 1):
            ok, frame = cap.read() if i in wanted else (cap.grab(), None)
            assert ok
            if i in wanted:
                out[i] = frame
    finally:
        cap.release()
    return out


def _crop_pixels(row: dict) -> np.ndarray:
    frame = _frames(row["clip"])[row["frame"]]
    x0, y0, side = row["box"]
    crop = np.ascontiguousarray(frame[y0 : y0 + side, x0 : x0 + side])
    if hashlib.sha256(crop.tobytes()).hexdigest() != row["sha256"]:
        pytest.skip("this OpenCV decodes the clip to other pixels than the reference's")
    return crop


@pytest.mark.skipif(not FOOTAGE.is_dir(), reason=f"real footage not available ({FOOTAGE})")
@pytest.mark.parametrize("row", _crops(), ids=lambda r: f"{r['clip']}-{r['frame']}")
def test_matches_mediapipe_on_real_crops(row):
    crop = _crop_pixels(row)
    side = row["box"][2]
    palms = hd.detect_palms(crop)
    assert len(palms) == len(row["palms"])
    for p, ref in zip(palms, row["palms"], strict=True):
        assert p.score == pytest.approx(ref["score"], abs=0.01)
        assert np.abs(p.box - np.array(ref["box"]) * side).max() < 0.002 * side
        assert np.abs(p.keypoints - np.array(ref["keypoints"]) * side).max() < 0.002 * side
    for p, ref in zip(palms, row["rects"], strict=True):
        r = hd.rect_from_palm(p)
        assert np.abs(np.array([r.x, r.y, r.width, r.height]) - np.array(ref[:4]) * side).max() < (
            0.003 * side
        )
        assert r.rotation == pytest.approx(ref[4], abs=0.005)
    hands = hd.detect_hands(crop)
    assert len(hands) == len(row["landmarks"])
    for hand, ref in zip(hands, row["landmarks"], strict=True):
        err = np.linalg.norm(hand.landmarks[:, :2] - np.array(ref)[:, :2], axis=1)
        # MediaPipe's and OpenCV's warps differ by rounding: well under a pixel
        # on most points (measured: median 0.05-0.5 px, max 0.2-1.6 px on 317-620 px crops)
        assert np.median(err) < 0.0015 * side
        assert err.max() < 0.004 * side
        assert np.abs(hand.landmarks[:, 2] - np.array(ref)[:, 2]).max() < 0.004 * side


class _Found:
    def __init__(self, points, score=0.9, cues=None):
        self.points = np.asarray(points, float)
        self.score = score
        self.flex_sign = 1
        self.cues = cues or {}


def test_stable_finder_waits_for_two_agreeing_detections_at_start_up(monkeypatch):
    base = np.array([[0.0, 0], [20, 0], [32, 0], [42, 0]])
    seq = iter(
        [
            None,  # no hand: the fallback is asked
            hd.HandDetection(base + [0, 10], 1, 0.9),  # first learned: remembered, None
            hd.HandDetection(base, 1, 0.9),  # moved 0.5 L: remembered, None
            hd.HandDetection(base + [1, 0], 1, 0.9),  # moved 0.05 L: returned
            hd.HandDetection(base + [40, 0], 1, 0.9),  # started: returned as it is
            hd.HandDetection(base, 1, 0.3),  # not confident: the fallback
        ]
    )
    monkeypatch.setattr(hd, "find_finger", lambda frame, **kw: next(seq))
    asked = []

    def fallback(frame):
        asked.append(1)
        return _Found(base, score=0.5)  # below min_score: not returned

    finder = hd.StableFinder(min_score=0.6, fallback=fallback, learned_every=1)
    finder.learned = True
    frame = np.zeros((8, 8, 3), np.uint8)
    assert finder(frame) is None and len(asked) == 1 and not finder.started
    assert finder(frame) is None
    assert finder(frame) is None
    assert np.allclose(finder(frame).points, base + [1, 0]) and finder.started
    assert np.allclose(finder(frame).points, base + [40, 0])
    assert finder(frame) is None and len(asked) == 2


def test_stable_finder_starts_on_learned_detections_a_few_calls_apart(monkeypatch):
    """At start-up a confident learned detection also agrees with one of the
    last ``learned_gap`` calls' (same shape, moved by at most
    LEARNED_GAP_SHIFT proximal lengths a call), not only the previous
    call's: the wider crop's right answers on rendered hands come every 2-3
    frames. Too far, another shape or too long ago: no start."""
    base = np.array([[0.0, 0], [20, 0], [32, 0], [42, 0]])  # proximal length 20
    bent = base + [[0, 0], [0, 0], [0, 5], [0, 10]]

    def run(answers, **kw):
        seq = iter(answers)
        monkeypatch.setattr(hd, "find_finger", lambda frame, **k: next(seq))
        finder = hd.StableFinder(min_score=0.6, fallback=lambda frame: None, learned_every=1, **kw)
        finder.learned = True
        frame = np.zeros((8, 8, 3), np.uint8)
        return [finder(frame) for _ in answers], finder

    det = hd.HandDetection
    out, finder = run([det(base, 1, 0.9), None, det(base + [10, 0], 1, 0.9)])
    assert out[:2] == [None, None] and np.allclose(out[2].points, base + [10, 0])
    assert finder.started
    # the same with the rule off (learned_gap=1: the previous call only)
    out, finder = run([det(base, 1, 0.9), None, det(base + [10, 0], 1, 0.9)], learned_gap=1)
    assert out == [None, None, None] and not finder.started
    # moved 1 L over two calls (more than 2 * LEARNED_GAP_SHIFT), another shape,
    # below min_score in between and 4 calls ago (LEARNED_GAP): none start
    assert 2 * hd.LEARNED_GAP_SHIFT < 1.0 and hd.LEARNED_GAP == 4
    for answers in (
        [det(base, 1, 0.9), None, det(base + [20, 0], 1, 0.9)],
        [det(base, 1, 0.9), None, det(bent, 1, 0.9)],
        [det(base, 1, 0.9), det(base, 1, 0.3), None, None, det(base, 1, 0.9)],
    ):
        out, finder = run(answers)
        assert all(o is None for o in out) and not finder.started


def test_stable_finder_asks_a_learned_detector_that_does_not_fire_less_often(monkeypatch):
    """``learned_every=3``: the learned detector is asked on the first call,
    then, while its last answer was not confident, on one call in three (the
    fallback answers every call it is not confident on); after a confident
    answer on every call, so that two consecutive ones can agree."""
    base = np.array([[0.0, 0], [20, 0], [32, 0], [42, 0]])
    answers = iter([None, hd.HandDetection(base, 1, 0.3), hd.HandDetection(base, 1, 0.9),
                    hd.HandDetection(base + [1, 0], 1, 0.9), None, None])  # fmt: skip
    asked = []

    def learned(frame, **kw):
        asked.append(calls[0])
        return next(answers)

    monkeypatch.setattr(hd, "find_finger", learned)
    finder = hd.StableFinder(min_score=0.6, fallback=lambda frame: None, learned_every=3)
    finder.learned = True
    frame = np.zeros((8, 8, 3), np.uint8)
    calls = [0]
    out = []
    for calls[0] in range(12):
        out.append(finder(frame))
    # asked on call 0 (nothing), 3 (score 0.3), 6 (confident), then 7 (agrees:
    # the track starts), 8 (nothing), and again from 11
    assert asked == [0, 3, 6, 7, 8, 11]
    assert [i for i, o in enumerate(out) if o is not None] == [7]
    assert np.allclose(out[7].points, base + [1, 0]) and finder.started


def test_stable_finder_falls_back_where_the_learned_detector_cannot_run():
    """At start-up the fallback's detection too must agree with the previous
    frame's (every joint within ``agree`` proximal lengths); then it is
    returned."""
    pts = np.array([[0.0, 0], [20, 0], [32, 0], [42, 0]])
    seq = iter([_Found(pts), _Found(pts + [0, 10]), _Found(pts + [0, 11]), _Found(pts + [50, 0])])
    finder = hd.StableFinder(fallback=lambda frame: next(seq), fallback_frames=2)
    finder.learned = False
    frame = np.zeros((8, 8, 3), np.uint8)
    assert finder(frame) is None  # first: remembered
    assert finder(frame) is None  # moved 0.5 L
    assert np.allclose(finder(frame).points, pts + [0, 11]) and finder.started
    assert np.allclose(finder(frame).points, pts + [50, 0])  # started: as it is


def test_stable_finder_can_wait_for_three_agreeing_fallback_frames():
    """``fallback_frames=3``: the fallback's detections must agree on three
    frames in a row before a track starts; a disagreeing one, or none,
    starts the count again."""
    pts = np.array([[0.0, 0], [20, 0], [32, 0], [42, 0]])
    seq = iter(
        [_Found(pts), _Found(pts + [1, 0]), None, _Found(pts), _Found(pts + [0, 10]),
         _Found(pts + [0, 11]), _Found(pts + [0, 12])]
    )  # fmt: skip
    finder = hd.StableFinder(fallback=lambda frame: next(seq), fallback_frames=3)
    finder.learned = False
    frame = np.zeros((8, 8, 3), np.uint8)
    for _ in range(6):
        assert finder(frame) is None and not finder.started
    assert np.allclose(finder(frame).points, pts + [0, 12]) and finder.started
    assert np.allclose(finder.take_start(pts + [0, 12])[1].points, pts + [0, 11])


def test_stable_finder_lets_a_finger_found_by_its_motion_move_between_the_two():
    """Detections found by their motion (an ``outline`` cue) agree with the
    same shape moved by at most ``agree_shift`` proximal lengths; the track
    then starts on the confirming frame."""
    pts = np.array([[0.0, 0], [20, 0], [32, 0], [42, 0]])
    bent = pts + [[0, 0], [0, 0], [0, 4], [0, 9]]  # another shape: tip 0.45 L off
    mv = {"outline": 1.0}
    seq = iter(
        [
            _Found(pts, cues=mv),
            _Found(bent, cues=mv),  # not the same shape
            _Found(pts + [0, 30], cues=mv),  # moved 1.5 L
            _Found(pts + [0, 40], cues=mv),  # the same shape, moved 0.5 L: agrees
        ]
    )
    finder = hd.StableFinder(fallback=lambda frame: next(seq), fallback_frames=2)
    finder.learned = False
    frame = np.zeros((8, 8, 3), np.uint8)
    assert finder(frame) is None  # first: remembered
    assert finder(frame) is None  # bent
    assert finder(frame) is None  # moved too far
    assert np.allclose(finder(frame).points, pts + [0, 40]) and finder.started
    assert finder.take_start(pts + [0, 40]) is None  # moved: starts on the confirming frame


def test_stable_finder_fallback_gap_lets_two_agreeing_detections_be_a_few_calls_apart():
    """``fallback_gap``: at start-up two fallback detections with a call
    between them (nothing confident found there) agree as consecutive ones
    do, with the shift allowed times the calls between them; the track
    starts on the later frame. Off (1): no start."""
    pts = np.array([[0.0, 0], [20, 0], [32, 0], [42, 0]])
    mv = {"outline": 1.0}
    frame = np.zeros((8, 8, 3), np.uint8)
    for gap, starts in ((3, True), (1, False)):
        seq = iter([_Found(pts, cues=mv), None, _Found(pts + [0, 15], cues=mv)])
        finder = hd.StableFinder(fallback=lambda frame, s=seq: next(s), fallback_gap=gap)
        finder.learned = False
        assert finder(frame) is None and finder(frame) is None
        out = finder(frame)
        assert (out is not None) == starts == finder.started
        if starts:
            assert np.allclose(out.points, pts + [0, 15])
            assert finder.take_start(pts + [0, 15]) is None
    # by colour (not moving): the same shape moved 0.5 L over two calls is too far
    seq = iter([_Found(pts), None, _Found(pts + [0, 10])])
    finder = hd.StableFinder(fallback=lambda frame: next(seq), fallback_gap=3, still_shift=0.15)
    finder.learned = False
    assert all(finder(frame) is None for _ in range(3)) and not finder.started


def test_stable_finder_lets_a_finger_found_by_colour_move_a_little_between_the_two():
    """Detections not found by their motion agree when every joint is within
    ``agree`` proximal lengths, or when the same shape moved by at most
    ``still_shift`` proximal lengths (here 0.25 L: every joint 0.25 L off)."""
    pts = np.array([[0.0, 0], [20, 0], [32, 0], [42, 0]])
    seq = iter([_Found(pts), _Found(pts + [0, 10]), _Found(pts + [0, 15])])
    finder = hd.StableFinder(fallback=lambda frame: next(seq), still_shift=0.3)
    finder.learned = False
    frame = np.zeros((8, 8, 3), np.uint8)
    assert finder(frame) is None  # first: remembered
    assert finder(frame) is None  # moved 0.5 L
    assert np.allclose(finder(frame).points, pts + [0, 15]) and finder.started
    assert finder.take_start(pts + [0, 15]) is None  # moved: starts on the confirming frame
    seq = iter([_Found(pts), _Found(pts + [0, 5])])
    finder = hd.StableFinder(fallback=lambda frame: next(seq), still_shift=0.15)
    finder.learned = False
    assert finder(frame) is None
    assert finder(frame) is None and not finder.started  # 0.25 L > 0.15 L


def test_stable_finder_gives_the_earlier_frame_of_a_fallback_start_once():
    """``take_start``: after two agreeing fallback detections, the earlier
    frame and its detection, for the confirming detection's points only, once."""
    pts = np.array([[0.0, 0], [20, 0], [32, 0], [42, 0]])
    seq = iter([_Found(pts), _Found(pts + [1, 0]), _Found(pts + [50, 0])])
    finder = hd.StableFinder(fallback=lambda frame: next(seq), fallback_frames=2)
    finder.learned = False
    frames = [np.full((8, 8, 3), v, np.uint8) for v in (10, 20, 30)]
    assert finder(frames[0]) is None and finder.take_start(pts) is None
    found = finder(frames[1])
    assert finder.take_start(pts + [9, 0]) is None  # not the confirming detection
    found = finder(frames[1])  # (started: returned as it is, no start kept)
    assert finder.take_start(found.points) is None
    seq = iter([_Found(pts), _Found(pts + [1, 0])])
    finder = hd.StableFinder(fallback=lambda frame: next(seq), fallback_frames=2)
    finder.learned = False
    finder(frames[0])
    found = finder(frames[1])
    before, earlier = finder.take_start(found.points)
    assert np.array_equal(before, frames[0]) and np.allclose(earlier.points, pts)
    assert finder.take_start(found.points) is None  # given once


def test_auto_finder_falls_back_to_the_model_based_search_on_a_rendered_hand():
    """--init auto's finder: the learned detector does not fire on our
    rendered hand, the model-based autoinit search finds it."""
    from fingermouse import autoinit, synth

    spec = synth.quick_scene("plain", n_frames=2)
    truth = synth.generate_truth(spec)
    frame = next(iter(synth.render_frames(spec, truth)))
    assert hd.find_finger(frame) is None or hd.find_finger(frame).score < 0.6
    finder = autoinit.auto_finder()
    # start-up: the fallback's detection must be seen on FALLBACK_START_FRAMES frames
    for _ in range(hd.FALLBACK_START_FRAMES - 1):
        assert finder(frame) is None
    found = finder(frame)
    assert isinstance(found, autoinit.Detection) and found.score >= 0.6
    length = np.linalg.norm(np.subtract(truth[0]["pip"], truth[0]["mcp"]))
    assert np.linalg.norm(found.points[3] - np.asarray(truth[0]["tip"])) < 0.35 * length


def test_a_wider_crop_finds_the_index_of_a_rendered_hand_whose_palm_is_small():
    """hand_detector.WIDE_RECT_SCALE: on desk_0013 (2 frames) the palm is
    found, but its usual 2.6x crop cuts off the finger; find_finger's wider
    crop gives the right index, and detect_hands (MediaPipe's graph) stays as
    it was."""
    from fingermouse import synth
    from fingermouse.family_eval import _good

    spec = synth.family_scene("desk", 13, n_frames=2)
    truth = synth.generate_truth(spec)
    frame = next(iter(synth.render_frames(spec, truth)))
    assert hd.detect_palms(frame)
    usual = [hd.finger_from_landmarks(h.landmarks, h.presence) for h in hd.detect_hands(frame)]
    assert not any(d.score >= 0.6 and _good(d.to_init(), truth[0]) for d in usual)
    found = hd.find_finger(frame)
    assert found is not None and found.score >= 0.6
    assert _good(found.to_init(), truth[0]) and found.flex_sign == truth[0]["flex_sign"]


def test_stable_finder_asks_for_the_wider_crop_before_the_first_start_only(monkeypatch):
    base = np.array([[0.0, 0], [20, 0], [32, 0], [42, 0]])
    wide = []

    def learned(frame, **kw):
        wide.append(kw["wide"])
        return hd.HandDetection(base, 1, 0.9)

    monkeypatch.setattr(hd, "find_finger", learned)
    finder = hd.StableFinder(min_score=0.6, fallback=lambda frame: None)
    finder.learned = True
    frame = np.zeros((8, 8, 3), np.uint8)
    assert finder(frame) is None  # start-up: waits for a second agreeing answer
    assert finder(frame) is not None and finder.started
    finder(frame)
    assert wide == [True, True, False]
