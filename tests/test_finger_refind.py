"""Losing the finger and finding it again (with an injected detector)."""

import threading
from dataclasses import dataclass

import numpy as np
import pytest

from fingermouse import synth
from fingermouse.geometry import JOINT_NAMES
from fingermouse.gestures import make_finger_mouse
from fingermouse.tracker import FingerTracker, TrackerParams

#: the doubt check answered at once (the default; these oracles read the
#: frame's index from the test's loop, which a detector call on a thread
#: would race)
SYNC = {"doubt_delay_s": 0.0}
SYNC_DOUBT = TrackerParams.from_flat(SYNC)


@dataclass(frozen=True)
class _Found:
    points: np.ndarray
    flex_sign: int
    score: float


class OracleDetector:
    """Finds the finger exactly where the ground truth says, when it is visible:
    isolates the tracker's lost/re-find logic from any real detector."""

    def __init__(self, truth):
        self.truth = truth
        self.calls = 0

    def __call__(self, frame):
        self.calls += 1
        row = self.truth[self.index]
        if not row["visible"]:
            return None
        return _Found(np.array([row[k] for k in JOINT_NAMES]), row["flex_sign"], 0.9)


@pytest.fixture(scope="module")
def leave_return():
    spec = synth.STANDARD_SCENES["leave_return"]
    truth = synth.generate_truth(spec)
    return truth, list(synth.render_frames(spec, truth))


def test_lost_while_away_and_found_again_on_return(leave_return):
    truth, frames = leave_return
    detector = OracleDetector(truth)
    tracker = FingerTracker(SYNC_DOUBT, detector=detector)
    tracker.initialize(frames[0], {k: truth[0][k] for k in JOINT_NAMES}, truth[0]["flex_sign"])
    mouse = make_finger_mouse()
    states, events = [], []
    for i in range(1, len(frames)):
        detector.index = i
        s = tracker.update(frames[i], truth[i]["t"])
        states.append(s)
        events.extend(e.to_json() | {"i": i} for e in mouse.update(s))
    visible = np.array([r["visible"] for r in truth[1:]])
    away = np.nonzero(~visible)[0]
    assert away.size > 10
    back = away[-1] + 1  # first visible frame after the absence (index into states)
    length = [np.linalg.norm(np.subtract(r["pip"], r["mcp"])) for r in truth[1:]]
    ok = [
        np.linalg.norm(s.points[3] - truth[i + 1]["tip"]) < 0.35 * length[i]
        for i, s in enumerate(states)
    ]
    assert any(ok[back : back + 10]), "not found again within 10 frames of the return"
    assert np.mean(ok[back + 10 :]) > 0.9
    assert detector.calls > 0
    kinds_away = [e["kind"] for e in events if away[0] + 1 <= e["i"] <= away[-1] + 1]
    assert not {"click", "double_click", "down"} & set(kinds_away)
    assert "lost" in [e["kind"] for e in events]
    assert "found" in [e["kind"] for e in events]


def test_without_detector_the_tracker_just_reports_low_confidence(leave_return):
    truth, frames = leave_return
    tracker = FingerTracker()
    tracker.initialize(frames[0], {k: truth[0][k] for k in JOINT_NAMES}, truth[0]["flex_sign"])
    conf, lost = [], []
    for f, r in zip(frames[1:], truth[1:], strict=True):
        conf.append(tracker.update(f, r["t"]).confidence)
        lost.append(tracker.lost)
    away = [c for c, r in zip(conf, truth[1:], strict=True) if not r["visible"]]
    assert np.median(away) < 0.1
    lost_away = [x for x, r in zip(lost, truth[1:], strict=True) if not r["visible"]]
    assert np.mean(lost_away) > 0.8


def test_with_the_real_detector_the_finger_is_found_within_10_frames_of_its_return(leave_return):
    """``--init auto``'s path end to end (fingermouse.autoinit as the detector):
    no press while the hand is away, tracked again within 10 frames of its
    return, and the mouse layer says lost, then found."""
    from fingermouse.evaluate import run_scene
    from fingermouse.gestures import events_from_track
    from fingermouse.tracker import TrackerParams

    truth, frames = leave_return
    rows, _ = run_scene(frames, truth, TrackerParams(), init="auto")
    visible = np.array([r["visible"] for r in truth])
    away = np.nonzero(~visible)[0]
    back = away[-1] + 1

    def ok(i: int) -> bool:  # the evaluation's criterion (fingermouse.evaluate.score_track)
        r, t = rows[i], truth[i]
        length = np.linalg.norm(np.subtract(t["pip"], t["mcp"]))
        return r["pip"] is not None and all(
            np.linalg.norm(np.subtract(r[k], t[k])) < 0.35 * length for k in ("pip", "tip")
        )

    assert np.mean([ok(i) for i in range(away[0] - 20)]) > 0.95  # before it leaves
    assert any(ok(i) for i in range(back, back + 10)), "not found again within 10 frames"
    assert np.mean([ok(i) for i in range(back + 10, len(rows))]) > 0.95
    # frames before the finger is first found have no state (as fingermouse track skips them)
    events = events_from_track([r for r in rows if r["theta1_deg"] is not None])
    t_away, t_back = truth[away[0]]["t"], truth[back]["t"]
    during = [e for e in events if t_away <= e["t"] < t_back]
    assert not [e for e in during if e.get("kind") in ("down", "click", "double_click")]
    kinds = [e.get("kind") for e in events]
    assert "lost" in kinds and "found" in kinds


def _plain_clip(n=40):
    spec = synth.quick_scene("plain", n_frames=n)
    truth = synth.generate_truth(spec)
    for row in truth:
        row.setdefault("visible", True)
    return truth, list(synth.render_frames(spec, truth))


class ShiftedDetector(OracleDetector):
    """The truth moved by ``shift`` px: a detection that disagrees with the track."""

    shift = np.array([0.0, 40.0])

    def __call__(self, frame):
        found = super().__call__(frame)
        return _Found(found.points + self.shift, found.flex_sign, found.score)


def test_a_doubtful_track_is_restarted_where_a_disagreeing_detector_finds_it():
    """With the confidence under ``doubt_confidence`` for ``doubt_frames``
    frames the detector is asked; its fingertip being far from the tracked
    one, and its finger explaining the image better, tracking restarts on its
    pose. Here the track is pushed 40 px off the finger and the detector is
    right. (The re-search of a low-confidence frame is off: it would find the
    finger itself, to a few pixels, before the detector is asked.)"""
    truth, frames = _plain_clip(12)
    detector = OracleDetector(truth)
    flat = {"doubt_confidence": 1.01, "doubt_frames": 3, "research_confidence": 0.0}
    tracker = FingerTracker(
        TrackerParams.from_flat(flat | SYNC),
        detector=detector,
    )
    tracker.initialize(frames[0], {k: truth[0][k] for k in JOINT_NAMES}, truth[0]["flex_sign"])
    states = []
    for i in range(1, 5):
        detector.index = i
        if i == 3:  # the track slips off the finger just before the check
            for b in tracker.engine.beliefs:
                b.estimate = b.estimate + np.r_[0, 0, 0, 0, ShiftedDetector.shift]
                b.previous_estimate = b.estimate.copy()
                b.particles = b.particles + np.r_[0, 0, 0, 0, ShiftedDetector.shift]
        states.append(tracker.update(frames[i], truth[i]["t"]))
    assert detector.calls == 1  # asked on the third doubtful frame
    restarted = states[2]
    want = np.array([truth[3][k] for k in JOINT_NAMES])
    assert np.allclose(restarted.points, want, atol=1.0)
    assert restarted.frame == 3


def test_a_worse_detection_does_not_restart_a_good_track():
    """A detection far from the track that explains the image worse (here the
    true finger shifted 40 px, onto the background) leaves the track alone."""
    truth, frames = _plain_clip(12)
    detector = ShiftedDetector(truth)
    tracker = FingerTracker(
        TrackerParams.from_flat({"doubt_confidence": 1.01, "doubt_frames": 3, **SYNC}),
        detector=detector,
    )
    tracker.initialize(frames[0], {k: truth[0][k] for k in JOINT_NAMES}, truth[0]["flex_sign"])
    for i in range(1, 8):
        detector.index = i
        s = tracker.update(frames[i], truth[i]["t"])
        assert np.linalg.norm(s.points[3] - truth[i]["tip"]) < 5  # on the finger throughout
    assert detector.calls == 1


def test_the_doubt_check_leaves_an_agreeing_track_alone():
    truth, frames = _plain_clip(20)
    detector = OracleDetector(truth)
    always_doubt = TrackerParams.from_flat({"doubt_confidence": 1.01, "doubt_frames": 1, **SYNC})
    tracker = FingerTracker(always_doubt, detector=detector)
    tracker.initialize(frames[0], {k: truth[0][k] for k in JOINT_NAMES}, truth[0]["flex_sign"])
    for i in range(1, 20):
        detector.index = i
        s = tracker.update(frames[i], truth[i]["t"])
        assert s.frame == i
    assert detector.calls >= 1  # asked, at most every doubt_every frames
    assert detector.calls <= 1 + 19 // tracker.params.recovery.doubt_every


def test_a_finger_cut_off_by_the_border_is_not_restarted_from(leave_return):
    """As the hand comes back in, a detection whose finger still touches the
    image border is not used (the model would learn a cut-off finger); the
    same finger fully inside is."""
    truth, frames = leave_return
    tracker = FingerTracker()
    tracker.initialize(frames[0], {k: truth[0][k] for k in JOINT_NAMES}, truth[0]["flex_sign"])
    p = np.array([truth[0][k] for k in JOINT_NAMES])
    length = np.linalg.norm(p[1] - p[0])
    inside = p - p.min(axis=0) + 0.3 * length  # the finger near the top-left corner, inside
    assert tracker._usable(_Found(inside, 1, 0.9))
    assert not tracker._usable(_Found(inside - [0.1 * length, 0.0], 1, 0.9))  # MCP at the border
    assert not tracker._usable(_Found(inside, 1, 0.5))  # scored too low


def test_a_finger_found_again_comes_in_with_its_speed(leave_return):
    """The hand comes back at ~35 px a frame: on the frame it is found again
    the parts' velocity is the image motion of the joints since the frame
    before, not zero, so that the next frame's prediction is where it went."""
    truth, frames = leave_return
    detector = OracleDetector(truth)
    tracker = FingerTracker(SYNC_DOUBT, detector=detector)
    tracker.initialize(frames[0], {k: truth[0][k] for k in JOINT_NAMES}, truth[0]["flex_sign"])
    for i in range(1, len(frames)):
        detector.index = i
        was_lost = tracker.lost
        state = tracker.update(frames[i], truth[i]["t"])
        if was_lost and not tracker.lost:  # found again on this frame
            break
    velocity = [b.estimate[4:6] - b.previous_estimate[4:6] for b in tracker.engine.beliefs]
    moved = np.subtract(truth[i]["mcp"], truth[i - 1]["mcp"])
    assert np.linalg.norm(moved) > 20
    assert np.linalg.norm(velocity[0] - moved) < 4.0, (velocity[0], moved)
    assert state.confidence > 0.6


@dataclass(frozen=True)
class _Learned:
    """A learned detection (it has the ``hand`` its landmarks came from)."""

    points: np.ndarray
    flex_sign: int
    score: float
    hand: object = "landmarks"


class ShiftedLearnedDetector(ShiftedDetector):
    def __call__(self, frame):
        found = super().__call__(frame)
        return _Learned(found.points, found.flex_sign, found.score)


@pytest.mark.parametrize("trust", [True, False])
def test_a_disagreeing_learned_detection_restarts_the_track_as_it_is(trust):
    """A learned detection (MediaPipe's landmarks on a real hand) far from the
    track restarts it without the likelihood's say (``trust_learned``); here
    it is 40 px off onto the background, which the likelihood would refuse."""
    truth, frames = _plain_clip(12)
    detector = ShiftedLearnedDetector(truth)
    params = TrackerParams.from_flat(
        {"doubt_confidence": 1.01, "doubt_frames": 3, "trust_learned": trust, **SYNC}
    )
    tracker = FingerTracker(params, detector=detector)
    tracker.initialize(frames[0], {k: truth[0][k] for k in JOINT_NAMES}, truth[0]["flex_sign"])
    states = []
    for i in range(1, 5):
        detector.index = i
        states.append(tracker.update(frames[i], truth[i]["t"]))
    assert detector.calls == 1
    shifted = np.array([truth[3][k] for k in JOINT_NAMES]) + ShiftedDetector.shift
    restarted = np.allclose(states[2].points, shifted, atol=1.0)
    assert restarted == trust


class _StartingDetector:
    """A detector that has just confirmed a start from the frame before
    (as ``hand_detector.StableFinder`` after two agreeing fallback detections)."""

    def __init__(self, before, found):
        self.start = (before, found)

    def __call__(self, frame):
        return None

    def take_start(self, points):
        start, self.start = self.start, None
        return start


def test_a_confirmed_start_is_learned_on_the_frame_before_and_this_one_tracked():
    """The start-up agreement delays the first output by a frame, not the
    track: the tracker learns from the earlier agreeing detection on its frame
    and tracks this one, exactly as a tracker started on the earlier frame."""
    truth, frames = _plain_clip(4)
    pts = [{k: truth[i][k] for k in JOINT_NAMES} for i in range(2)]
    ref = FingerTracker(TrackerParams(seed=3))
    ref.initialize(frames[0], pts[0], truth[0]["flex_sign"])
    want = [ref.update(frames[i], truth[i]["t"]) for i in (1, 2)]

    earlier = _Found(np.array(list(pts[0].values())), truth[0]["flex_sign"], 0.9)
    tracker = FingerTracker(TrackerParams(seed=3), detector=_StartingDetector(frames[0], earlier))
    got = [tracker.initialize(frames[1], pts[1], truth[1]["flex_sign"], frame_index=1,
                              t=truth[1]["t"])]  # fmt: skip
    got.append(tracker.update(frames[2], truth[2]["t"]))
    for g, w in zip(got, want, strict=True):
        assert g.frame == w.frame
        assert np.array_equal(g.points, w.points) and g.confidence == w.confidence


class FrameOracle:
    """The truth of the frame it is given (looked up by its pixels, so it can
    run on the doubt check's thread), a learned detection."""

    def __init__(self, truth, frames):
        self.truth = truth
        self.index = {f.tobytes(): i for i, f in enumerate(frames)}
        self.asked: list[int] = []

    def __call__(self, frame):
        i = self.index[frame.tobytes()]
        self.asked.append(i)
        row = self.truth[i]
        return _Learned(np.array([row[k] for k in JOINT_NAMES]), row["flex_sign"], 0.9)


def test_the_doubt_check_runs_on_a_thread_and_is_answered_later_on_its_frame():
    """Asked at frame 3 (t = 0.1 s), the detector runs on a thread; its answer
    is used at the first frame ``doubt_delay_s`` (0.1 s) later, frame 6,
    whatever the thread's speed; the track restarts from the detection on
    frame 3, where it was made, and frames 4-6 are tracked again. (Never
    lost, and no re-search of low-confidence frames, which would find the
    finger by itself.)"""
    truth, frames = _plain_clip(12)
    detector = FrameOracle(truth, frames)
    flat = {"doubt_confidence": 1.01, "doubt_frames": 3, "lost_confidence": 0.0}
    params = TrackerParams.from_flat(flat | {"research_confidence": 0.0, "doubt_delay_s": 0.1})
    tracker = FingerTracker(params, detector=detector)
    tracker.initialize(frames[0], {k: truth[0][k] for k in JOINT_NAMES}, truth[0]["flex_sign"])
    off = np.r_[0, 0, 0, 0, ShiftedDetector.shift]
    states = {}
    for i in range(1, 8):
        if i == 3:  # the track slips off the finger just before the check
            for b in tracker.engine.beliefs:
                b.estimate, b.previous_estimate = b.estimate + off, b.estimate + off
                b.particles = b.particles + off
        states[i] = tracker.update(frames[i], truth[i]["t"])
        if i == 3:
            assert tracker._question is not None  # asked, not yet answered
    assert detector.asked == [3]
    truth_at = {i: np.array([truth[i][k] for k in JOINT_NAMES]) for i in states}
    for i in (3, 4, 5):
        assert np.linalg.norm(states[i].points[3] - truth_at[i][3]) > 20  # still off
    # restarted on frame 3 and frames 4-6 tracked again: on the finger at frame 6
    assert np.abs(states[6].points - truth_at[6]).max() < 5.0
    assert states[6].frame == 6 and tracker._question is None


def test_realtime_settings_take_the_doubt_check_off_the_frame_path():
    from fingermouse.params import (
        REALTIME_DOUBT_DELAY_S,
        REALTIME_DOUBT_EVERY_S,
        REALTIME_DOUBT_PATIENCE_S,
    )

    p = TrackerParams()
    assert p.recovery.doubt_delay_s == 0.0  # offline: answered on the frame
    assert p.realtime().recovery.doubt_delay_s == REALTIME_DOUBT_DELAY_S
    assert p.realtime().recovery.doubt_patience_s == REALTIME_DOUBT_PATIENCE_S
    assert p.recovery.doubt_every_s == 0.0  # offline: counted in frames only
    assert p.realtime().recovery.doubt_every_s == REALTIME_DOUBT_EVERY_S
    own = TrackerParams.from_flat(
        {"doubt_delay_s": 0.5, "doubt_patience_s": 2.0, "doubt_every_s": 1.0}
    )
    assert own.realtime() == own  # settings of one's own are kept


@pytest.mark.parametrize("every_s, asked", [(0.0, list(range(1, 12))), (0.2, [1, 7])])
def test_doubt_checks_are_spaced_in_seconds_when_asked_to(every_s, asked):
    """``doubt_every_s``: at 30 fps, checks due on every frame (``doubt_every``
    1) are asked 0.2 s apart, 6 frames; without it, on every frame."""
    truth, frames = _plain_clip(12)
    detector = FrameOracle(truth, frames)
    flat = {"doubt_confidence": 1.01, "doubt_frames": 1, "doubt_every": 1, "lost_confidence": 0.0}
    params = TrackerParams.from_flat(flat | {"research_confidence": 0.0, "doubt_every_s": every_s})
    tracker = FingerTracker(params, detector=detector)
    tracker.initialize(frames[0], {k: truth[0][k] for k in JOINT_NAMES}, truth[0]["flex_sign"])
    for i in range(1, 12):
        tracker.update(frames[i], truth[i]["t"])
    assert detector.asked == asked


class GatedOracle(FrameOracle):
    """A :class:`FrameOracle` that answers only once ``gate`` is set: a
    detector slowed by a busy machine. It notes whether it gave up waiting
    (which only happens if the tracker waited for it)."""

    def __init__(self, truth, frames):
        super().__init__(truth, frames)
        self.gate = threading.Event()
        self.timed_out = False

    def __call__(self, frame):
        i = self.index[frame.tobytes()]
        self.asked.append(i)
        self.timed_out |= not self.gate.wait(20.0)
        row = self.truth[i]
        return _Learned(np.array([row[k] for k in JOINT_NAMES]), row["flex_sign"], 0.9)


def _slipping_tracker(truth, frames, flat):
    """A tracker whose track slips off the finger just before frame 3's
    doubt check (as in the test above), with a :class:`GatedOracle`."""
    detector = GatedOracle(truth, frames)
    base = {"doubt_confidence": 1.01, "doubt_frames": 3, "lost_confidence": 0.0}
    params = TrackerParams.from_flat(base | {"research_confidence": 0.0} | flat)
    tracker = FingerTracker(params, detector=detector)
    tracker.initialize(frames[0], {k: truth[0][k] for k in JOINT_NAMES}, truth[0]["flex_sign"])
    off = np.r_[0, 0, 0, 0, ShiftedDetector.shift]
    states = {}
    for i in (1, 2, 3):
        if i == 3:
            for b in tracker.engine.beliefs:
                b.estimate, b.previous_estimate = b.estimate + off, b.estimate + off
                b.particles = b.particles + off
        states[i] = tracker.update(frames[i], truth[i]["t"])
    return tracker, detector, states


def test_with_patience_a_slow_doubt_answer_is_taken_when_ready_without_waiting():
    """Real-time settings: a frame due to take the answer (from frame 6, 0.1 s
    on) does not wait for a detector that is not done; the answer is taken
    at the first frame after it is, and the frames since frame 3 are tracked
    again from it."""
    truth, frames = _plain_clip(12)
    tracker, detector, states = _slipping_tracker(
        truth, frames, {"doubt_delay_s": 0.1, "doubt_patience_s": 1.0}
    )
    for i in range(4, 9):
        states[i] = tracker.update(frames[i], truth[i]["t"])
        assert tracker._question is not None  # still waiting, not waited for
    detector.gate.set()
    tracker._question._thread.join()
    states[9] = tracker.update(frames[9], truth[9]["t"])
    assert not detector.timed_out and detector.asked == [3]
    assert tracker._question is None
    tip = np.array(truth[9]["tip"])
    for i in (4, 5):  # off the finger while the detector has not answered
        assert np.linalg.norm(states[i].points[3] - np.array(truth[i]["tip"])) > 20
    assert np.abs(states[9].points[3] - tip).max() < 5.0  # restarted from frame 3's answer


def test_with_patience_a_doubt_answer_too_late_is_dropped_and_no_check_asked_meanwhile():
    """Not done within ``doubt_patience_s`` past the delay (frame 9 here), the
    answer is given up on and the track goes on; no check is asked while the
    dropped call still runs (the detector answers one call at a time), and
    the next one is asked once it is done."""
    truth, frames = _plain_clip(12)
    tracker, detector, states = _slipping_tracker(
        truth, frames, {"doubt_delay_s": 0.1, "doubt_patience_s": 0.1, "doubt_every": 1}
    )
    for i in range(4, 11):
        states[i] = tracker.update(frames[i], truth[i]["t"])
        assert (tracker._question is None) == (i >= 9)
    dropped = tracker._dropped
    assert dropped is not None and detector.asked == [3]  # none asked at 9 or 10
    detector.gate.set()
    dropped._thread.join()
    states[11] = tracker.update(frames[11], truth[11]["t"])
    assert not detector.timed_out
    assert tracker._question is not None and tracker._question.frame_index == 11
    # frame 3's answer was never used: the track is still off the finger
    assert np.linalg.norm(states[11].points[3] - np.array(truth[11]["tip"])) > 20


def test_a_track_left_behind_in_the_blur_is_found_by_the_re_search():
    """``fast_blur`` at 15 fps: a fast move with a turn leaves the track a
    finger length behind at frames 3-4; at frame 5 the finger is sharp again
    and the re-search (the last confident shape, turned and shifted over a
    grid) restarts the track on it. With the re-search off, the track stays
    behind. No detector is involved."""
    from dataclasses import replace

    from fingermouse.evaluate import scene_spec

    spec = scene_spec("fast_blur", fps=15.0)
    truth = synth.generate_truth(spec)
    frames = []
    for frame in synth.render_frames(spec, truth):
        frames.append(frame)
        if len(frames) == 7:
            break
    pose = {k: truth[0][k] for k in JOINT_NAMES}
    errors = {}
    for on in (True, False):
        params = TrackerParams()
        if not on:
            params = replace(params, recovery=replace(params.recovery, research_confidence=0.0))
        tracker = FingerTracker(params)
        tracker.initialize(frames[0], pose, truth[0]["flex_sign"])
        for i in range(1, 7):
            state = tracker.update(frames[i], truth[i]["t"])
        true_points = np.array([truth[6][k] for k in JOINT_NAMES])
        errors[on] = np.linalg.norm(state.points - true_points, axis=1) / tracker.finger_length
    assert errors[True][[1, 3]].max() < 0.35  # PIP and tip tracked again
    assert errors[False][[1, 3]].max() > 0.5  # still behind without it


def test_the_bend_search_turns_the_distal_parts_about_their_joints():
    """``likelihood.search_bends`` on a straight finger whose true pose has
    the PIP bent by 30 deg and the DIP by a further 20 deg (scorers that
    prefer the true part states): the middle part turns about the PIP, the
    distal part with it and then about the DIP, and the proximal part stays."""
    from fingermouse.likelihood import search_bends, turned_shifted

    straight = np.array([[40.0, 0, 0, 40, 0, 0], [25.0, 0, 0, 25, 40, 0], [20.0, 0, 0, 20, 65, 0]])
    zero = np.zeros(1)
    b1, b2 = np.radians([30.0]), np.radians([20.0])
    mid = turned_shifted(straight[1:2], straight[1, 4:6], b1, zero, zero)[0, 0]
    dist = turned_shifted(straight[2:3], straight[1, 4:6], b1, zero, zero)[0, 0]
    dist = turned_shifted(dist[None], dist[4:6], b2, zero, zero)[0, 0]
    want = [straight[0], mid, dist]
    # the DIP of the bent pose is the middle part's end
    assert np.allclose(dist[4:6], mid[4:6] + mid[[0, 2]])
    scorers = [lambda x, w=w: -np.abs(x - w).sum(axis=1) for w in want]
    found, _ = search_bends(scorers, straight, np.ones(3))
    assert np.allclose(found, want, atol=1e-9)


def test_the_turned_and_shifted_search_refines_its_best_few():
    """``likelihood.search_turned_shifted`` with a planted answer: a part whose
    score has a low peak on a coarse grid node (8, 8) and a high, sharp one
    between nodes at (-6, -2) (turns cost score). The coarse grid's best is
    the low peak; refined alone (``starts=1``) it stays there, while the grid's
    six best include the nodes around the high peak, whose refinement finds it."""
    from fingermouse.likelihood import search_turned_shifted

    part = np.array([[10.0, 0.0, 0.0, 10.0, 0.0, 0.0]])

    def score(x):
        turn = np.abs(np.arctan2(x[:, 2], x[:, 0]))
        low = np.sum((x[:, 4:6] - [8.0, 8.0]) ** 2, axis=1)
        high = np.sum((x[:, 4:6] - [-6.0, -2.0]) ** 2, axis=1)
        return 5 * np.exp(-low / 4.5) + 10 * np.exp(-high / 8) - 3 * turn

    for starts, want in ((1, [8.0, 8.0]), (6, [-6.0, -2.0])):
        found, conf = search_turned_shifted([score], part, np.zeros(2), np.array([10.0]), 4.0, 3,
                                            starts)  # fmt: skip
        assert np.linalg.norm(found[0, 4:6] - want) < 0.5, (starts, found)
        assert abs(np.arctan2(found[0, 2], found[0, 0])) < 1e-9  # not turned
    assert conf > 0.95


@pytest.mark.parametrize("cut", [5, 12, 45, 100])
def test_a_hand_gone_at_once_gives_no_press(leave_return, cut):
    """The hand vanishes between two frames (cut from the clip's first ``cut``
    frames, key up, to its frames without the hand). The given start arms the
    key at once, and before the loss is declared the faded finger bends in the
    model: the tracker reported a key-down (finger events, TRACK.jsonl; frames
    5, 8, 12, 45, 101 of these cuts) before the rule that a press begins only
    on a frame that does not count towards a loss. The mouse layer's own
    confidence gate drops those frames (docs/gestures.md), and is checked
    here too."""
    truth, frames = leave_return
    away = [i for i, r in enumerate(truth) if not r["visible"]][5:25]
    assert truth[cut - 1]["key"] == "up"
    seq = frames[:cut] + [frames[i] for i in away]
    tracker = FingerTracker()
    tracker.initialize(seq[0], {k: truth[0][k] for k in JOINT_NAMES}, truth[0]["flex_sign"])
    mouse = make_finger_mouse()
    kinds, keys = [], []
    for i, frame in enumerate(seq[1:], start=1):
        state = tracker.update(frame, i / 30.0)
        keys.append(state.key)
        kinds += [e.kind for e in mouse.update(state) if i >= cut]
    assert "down" not in keys[cut - 1 :]
    assert not {"down", "click", "double_click"} & set(kinds)


def test_the_bend_search_turns_every_distal_part_as_one_turn_at_a_time_would():
    """The bend grid's distal parts, turned about their DIP joints all at once,
    are bit for bit those of ``turned_shifted`` applied one turn at a time
    (the loop this replaced): the same arithmetic, the search's result unchanged."""
    from fingermouse.likelihood import search_bends, turned_shifted

    rng = np.random.default_rng(3)
    states = np.array(
        [[40.0, 3, -2, 41, 100, 80], [25.0, 1, 0, 24, 140, 82], [20.0, 2, -1, 19, 165, 81]]
    )
    states += rng.normal(0, 0.5, states.shape)
    seen = []

    def distal(x):
        seen.append(x.copy())
        return -np.abs(x[:, 0] - 15.0)

    scorers = [lambda x: np.zeros(len(x)), lambda x: np.zeros(len(x)), distal]
    search_bends(scorers, states, np.ones(3))
    turns = np.radians(np.arange(-60.0, 60.0 + 1e-9, 10.0))
    b1, b2 = (a.ravel() for a in np.meshgrid(turns, turns))
    zeros = np.zeros(len(b1))
    want = turned_shifted(states[2:3], states[1, 4:6], b1, zeros, zeros)[:, 0]
    for k in range(len(b2)):
        want[k] = turned_shifted(
            want[k : k + 1], want[k, 4:6], b2[k : k + 1], zeros[:1], zeros[:1]
        )[0, 0]
    assert np.array_equal(seen[0], want)
