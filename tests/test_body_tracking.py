"""Full-body SV-MAP tracker (walker.body_tracking): kernels, model, tracker, command."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from walker.body import ANGLE_NAMES, BodyShape, Pose, forward_kinematics
from walker.body_tracking import _kernels
from walker.body_tracking.evaluate import score_frame
from walker.body_tracking.likelihood import LikelihoodParams, PartCue, compute_features
from walker.body_tracking.model import PART_SETS, BodyModel, apply_state, truth_joints
from walker.body_tracking.scenes import ClipSpec, generate_clip, motion_script, render_clip
from walker.body_tracking.tracker import BodyTracker, TrackerParams


def _frame(rng: np.random.Generator, h: int = 60, w: int = 80) -> np.ndarray:
    img = rng.uniform(0, 255, (h, w, 3)).astype(np.uint8)
    return cv2.GaussianBlur(img, (0, 0), 2.0)


def _kernel_args(rng: np.random.Generator, k: int = 40):
    feats = compute_features(_frame(rng))
    depth = np.zeros(feats.shape, np.uint8)
    depth[10:30, 20:50] = 5  # another part in front here
    states = np.tile([20.0, -3.0, 3.0, 20.0, 30.0, 15.0], (k, 1)) + rng.normal(0, 4, (k, 6))
    states[0] = [20.0, 0.0, 0.0, -20.0, 30.0, 15.0]  # mirrored: impossible
    states[1, 4] = -200.0  # far outside the image
    edge_q = rng.uniform(-0.2, 1.2, (10, 2))
    edge_t = rng.normal(0, 1, (10, 2))
    app_q = rng.uniform(0, 1, (12, 2))
    app_ref = rng.uniform(0, 20, (12, 3)).astype(np.float32)
    app_w = (rng.uniform(size=12) > 0.2).astype(float)
    params = LikelihoodParams().vector(20.0, 1.3)
    return (
        states,
        edge_q,
        edge_t,
        app_q,
        app_ref,
        app_w,
        feats.grad,
        feats.colour,
        depth,
        3,
        params,
    )


def test_likelihood_kernel_matches_numpy_twin():
    args = _kernel_args(np.random.default_rng(0))
    fast = _kernels.part_log_likelihood(*args)
    ref = _kernels.part_log_likelihood_ref(*args)
    assert np.isneginf(fast[0]) and np.isneginf(ref[0])
    np.testing.assert_allclose(fast[1:], ref[1:], rtol=1e-5, atol=1e-5)
    # the occlusion map matters (else the test above would not test it)
    a = list(args)
    a[8] = np.zeros_like(a[8])
    assert not np.allclose(_kernels.part_log_likelihood(*a)[1:], fast[1:])


def test_likelihood_looks_kernel_matches_numpy_twin():
    """log phi and its appearance + shape terms from one pass: the first
    output is ``part_log_likelihood``'s (to rounding), both match the twin."""
    args = _kernel_args(np.random.default_rng(0))
    ll, looks = _kernels.part_log_likelihood_looks(*args)
    ll_ref, looks_ref = _kernels.part_log_likelihood_looks_ref(*args)
    np.testing.assert_allclose(ll, _kernels.part_log_likelihood(*args), rtol=1e-12)
    assert np.isneginf(looks[0]) and np.isneginf(looks_ref[0])
    np.testing.assert_allclose(ll[1:], ll_ref[1:], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(looks[1:], looks_ref[1:], rtol=1e-5, atol=1e-5)
    assert not np.allclose(ll[1:], looks[1:])  # the edge term is in one only


def test_appearance_map_matches_numpy_twin():
    rng = np.random.default_rng(2)
    blurred = cv2.GaussianBlur(rng.uniform(0, 255, (30, 40, 3)).astype(np.float32), (0, 0), 1.2)
    fast = _kernels.appearance_map(blurred, 1 / 0.035, 30.0, 1 / 0.45)
    assert fast.dtype == np.float32 and fast.shape == blurred.shape
    np.testing.assert_array_equal(
        fast, _kernels.appearance_map_ref(blurred, 1 / 0.035, 30.0, 1 / 0.45)
    )


def test_sample_colours_matches_numpy_twin():
    rng = np.random.default_rng(1)
    feats = compute_features(_frame(rng))
    state = np.array([15.0, -2.0, 2.0, 15.0, 40.0, 20.0])
    q = rng.uniform(-1, 3, (30, 2))
    c1, in1 = _kernels.sample_colours(state, q, feats.colour)
    c2, in2 = _kernels.sample_colours_ref(state, q, feats.colour)
    np.testing.assert_array_equal(in1, in2)
    np.testing.assert_allclose(c1, c2, rtol=1e-5, atol=1e-4)
    assert 0 < in1.sum() < len(q)


def _pose_joints(angles: dict[str, float], direction: int, height: float = 150.0):
    shape = BodyShape(height)
    full = {n: float(angles.get(n, 0.0)) for n in ANGLE_NAMES}
    pts = forward_kinematics(shape, Pose.from_angles(200.0, 150.0, full), direction)
    return truth_joints(pts)


@pytest.mark.parametrize("direction", [1, -1])
@pytest.mark.parametrize("n_parts", [6, 10, 12, 14])
def test_model_angles_recover_the_planted_pose(direction, n_parts):
    rng = np.random.default_rng(n_parts + direction)
    planted = {n: float(rng.uniform(-40, 40)) for n in ANGLE_NAMES}
    model = BodyModel(_pose_joints(planted, direction), direction, 150.0, n_parts)
    assert model.names == PART_SETS[n_parts]
    got = model.angles_deg(model.states0)
    for name in ANGLE_NAMES:
        if got[name] is None:
            assert n_parts < 12 and name.startswith("ankle") or n_parts == 6
            continue
        assert got[name] == pytest.approx(planted[name], abs=1e-6), name


def test_shared_joints_coincide_at_the_start():
    joints = _pose_joints({"hip_near": 20, "knee_near": 30, "elbow_far": 40}, 1)
    model = BodyModel(joints, 1, 150.0, 12)
    for a, b, name in model.edges:
        pa = apply_state(model.states0[a], np.array(model.templates[a].joints[name]))
        pb = apply_state(model.states0[b], np.array(model.templates[b].joints[name]))
        np.testing.assert_allclose(pa, pb, atol=1e-9)
        np.testing.assert_allclose(pa, joints[name], atol=1e-9)


def test_likelihood_peaks_at_the_rendered_part():
    spec = ClipSpec("t", width=320, height=240, body_height=110, walk_frames=4, segments=("walk",))
    truth = generate_clip(spec)
    frame = next(render_clip(truth))
    tracker = BodyTracker(TrackerParams(), np.random.default_rng(0))
    tracker.initialize(frame, truth.joints_at(0), 1, float(truth.shape(0).height))
    feats = compute_features(frame)
    k = tracker.model.index["shank_near"]
    x = tracker.model.states0[k]
    shifts = np.array([-8.0, -4.0, 0.0, 4.0, 8.0])
    states = np.tile(x, (5, 1))
    states[:, 4] += shifts
    tracker._set_depth(feats, tracker.model.states0)
    ll = tracker.cues[k].log_likelihood(states, feats)
    assert int(np.argmax(ll)) == 2


def test_appearance_of_a_hidden_part_is_borrowed_from_its_other_side():
    cue = PartCue(np.zeros((1, 2)), np.ones((1, 2)), np.zeros((3, 2)), np.zeros(10))
    other = PartCue(np.zeros((1, 2)), np.ones((1, 2)), np.zeros((3, 2)), np.zeros(10))
    cue.app_ref, cue.app_w = np.zeros((3, 3), np.float32), np.array([1.0, 0.0, 0.0])
    other.app_ref = np.full((3, 3), 7.0, np.float32)
    other.app_w = np.array([1.0, 1.0, 0.0])
    cue.borrow(other)
    np.testing.assert_array_equal(cue.app_w, [1.0, 1.0, 0.0])
    np.testing.assert_array_equal(cue.app_ref[1], [7.0, 7.0, 7.0])
    assert cue.app_ref[0, 0] == 0.0


def test_motion_script_is_long_and_has_every_activity():
    spec = ClipSpec("s")
    angles, dirs, hops, segs = motion_script(spec, np.random.default_rng(0))
    assert angles.shape[0] >= 760 and angles.shape == (dirs.size, 12)
    kinds = {s for s, _, _ in segs}
    assert {"walk", "turn", "arms", "bend", "jacks"} <= kinds
    assert set(np.unique(dirs)) == {-1, 1}  # turns to walk back
    assert hops.max() > 0


@pytest.fixture(scope="module")
def short_clip():
    spec = ClipSpec(
        "short", seed=5, width=320, height=240, body_height=110, walk_frames=16, segments=("walk",)
    )
    truth = generate_clip(spec)
    return truth, list(render_clip(truth))


@pytest.mark.parametrize("method", ["svmap", "mfmc", "mict"])
def test_tracker_runs_every_method_on_the_same_network(short_clip, method):
    truth, frames = short_clip
    tracker = BodyTracker(TrackerParams(method=method, n_samples=20), np.random.default_rng(0))
    st = tracker.initialize(frames[0], truth.joints_at(0), 1, float(truth.shape(0).height))
    for f in frames[1:4]:
        st = tracker.update(f)
    rec = st.to_json(tracker.names, 0.1)
    assert set(rec["parts"]) == set(PART_SETS[10])
    assert len(rec["parts"]["torso"]["corners"]) == 4
    assert set(rec["angles_deg"]) == set(ANGLE_NAMES)
    assert rec["angles_deg"]["ankle_near"] is None  # no feet in the 10-part body
    assert 0.0 <= rec["confidence"] <= 1.0
    assert len(tracker.network.edges) == 9  # a tree over the 10 parts


def test_svmap_tracks_a_short_walk(short_clip):
    truth, frames = short_clip
    tracker = BodyTracker(TrackerParams(), np.random.default_rng(0))
    st = tracker.initialize(frames[0], truth.joints_at(0), 1, float(truth.shape(0).height))
    held, errs = [], []
    for i, f in enumerate(frames[1:], start=1):
        st = tracker.update(f)
        ok, ang, _ = score_frame(tracker, st, truth, i)
        held.append(ok)
        errs.append(ang)
    assert np.mean(held) >= 0.9
    assert np.nanmean(errs) < 8.0


def test_track_body_command_writes_one_record_per_frame(short_clip, tmp_path):
    from walker.cli import main

    truth, frames = short_clip
    video = tmp_path / "clip.mp4"
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (w, h))
    for f in frames[:6]:
        writer.write(f)
    writer.release()
    init = tmp_path / "init.json"
    j0 = truth.joints_at(0)
    init.write_text(json.dumps({"joints": {k: v.tolist() for k, v in j0.items()}, "direction": 1}))
    out, overlay = tmp_path / "track.jsonl", tmp_path / "overlay.mp4"
    rc = main(
        [
            "track-body",
            str(video),
            "--init",
            str(init),
            "--samples",
            "20",
            "--out",
            str(out),
            "--overlay",
            str(overlay),
        ]
    )
    assert rc == 0
    rows = [json.loads(x) for x in out.read_text().splitlines()]
    assert [r["frame"] for r in rows] == list(range(6))
    assert set(rows[0]["joints"]) >= {"hip", "neck", "knee_near", "elbow_far"}
    assert overlay.stat().st_size > 0


def test_svmap_span_angles_for_the_capture(short_clip):
    from walker.body_tracking.capture_hook import svmap_span_angles

    truth, frames = short_clip
    m = 6
    out = svmap_span_angles(
        frames[:m],
        truth.torso[:m],
        np.full(m, float(truth.shape(0).height)),
        1,
        truth.angles[0],
        params=TrackerParams(n_parts=12, n_samples=20),
    )
    assert out.shape == (m, 12) and np.all(np.isfinite(out))
    np.testing.assert_allclose(out[0], truth.angles[0], atol=1e-6)  # the start is the pose given
    err = np.abs((out[1:] - truth.angles[1:m] + 180) % 360 - 180)
    assert np.median(err) < 8.0
    # a hidden part's angles come from the prior: every part "hidden" at a
    # threshold above 1, none at 0; the far upper arm is mostly hidden in a walk
    args = (frames[:m], truth.torso[:m], np.full(m, float(truth.shape(0).height)), 1)
    prior = np.full((m, 12), 7.0)
    prm = TrackerParams(n_parts=10, n_samples=20)
    every = svmap_span_angles(
        *args, truth.angles[0], params=prm, prior=prior, hidden_below=1.01, fallback=prior
    )
    np.testing.assert_allclose(every[1:], 7.0)
    none = svmap_span_angles(*args, truth.angles[0], params=prm, prior=prior, hidden_below=0.0)
    plain = svmap_span_angles(*args, truth.angles[0], params=prm)
    np.testing.assert_array_equal(none, plain)
    half = svmap_span_angles(*args, truth.angles[0], params=prm, prior=prior, hidden_below=0.5)
    far = [ANGLE_NAMES.index(n) for n in ("shoulder_far", "elbow_far")]
    assert np.any(half[1:, far] == 7.0) and not np.any(half[1:, ANGLE_NAMES.index("torso")] == 7.0)


def test_with_svmap_angles_replaces_only_the_angles(short_clip):
    from dataclasses import dataclass

    from walker.body_tracking.capture_hook import with_svmap_angles

    @dataclass(frozen=True)
    class Track:  # the fields of walker.hwta.TrackingResult this uses
        angles: np.ndarray
        anchors: tuple[int, ...]

    @dataclass(frozen=True)
    class Walk:
        angles_deg: dict

    truth, frames = short_clip
    m = 4
    walk = Walk({n: truth.angles[:m, j] for j, n in enumerate(ANGLE_NAMES)})
    track = Track(np.zeros((m, 12)), (1, 2))
    out = with_svmap_angles(
        track, frames[:m], walk, truth.torso[:m], np.full(m, float(truth.shape(0).height)), 1
    )
    assert out.anchors == (1, 2)
    np.testing.assert_allclose(out.angles[0], truth.angles[0], atol=1e-6)


def test_fused_annealer_matches_its_numpy_twin(short_clip):
    """One SV-MAP step through ``_kernels.anneal_body`` and through its twin
    (svmap's *_ref kernels around ``part_log_likelihood_ref``) from the same
    draws gives the same estimates."""
    truth, frames = short_clip
    out = []
    for kernel in (_kernels.anneal_body, _kernels.anneal_body_ref):
        prm = TrackerParams(n_samples=10, n_parts=6, refind=None, steps=2, first_iterations=2)
        tracker = BodyTracker(prm, np.random.default_rng(3))
        tracker.kernel = kernel
        tracker.initialize(frames[0], truth.joints_at(0), 1, float(truth.shape(0).height))
        out.append(tracker.update(frames[1]).states)
    np.testing.assert_allclose(out[0], out[1], rtol=1e-6, atol=1e-5)


def test_fused_and_general_svmap_paths_agree(short_clip):
    """The fused kernel and svmap's general loop (calling the likelihoods)
    are the same algorithm: the same first step from the same draws."""
    truth, frames = short_clip
    out = []
    for fused in (True, False):
        prm = TrackerParams(n_samples=10, refind=None, fused=fused)
        tracker = BodyTracker(prm, np.random.default_rng(4))
        tracker.initialize(frames[0], truth.joints_at(0), 1, float(truth.shape(0).height))
        out.append(tracker.update(frames[1]).states)
    np.testing.assert_allclose(out[0], out[1], rtol=1e-5, atol=1e-3)


def test_refind_puts_a_lost_forearm_back(short_clip):
    """A far arm moved 70 degrees off its place is found again by the limb
    search; a limb already in place is left alone."""
    from walker.body_tracking.refind import RefindParams, limb_chains, refind_chain

    truth, frames = short_clip
    tracker = BodyTracker(TrackerParams(), np.random.default_rng(0))
    tracker.initialize(frames[0], truth.joints_at(0), 1, float(truth.shape(0).height))
    model = tracker.model
    feats = compute_features(frames[0])
    chains = {model.names[c.upper]: c for c in limb_chains(model)}
    assert set(chains) == {"upper_arm_near", "upper_arm_far", "thigh_near", "thigh_far"}
    assert [model.names[c.upper] for c in limb_chains(model)][:2] == [
        "upper_arm_near",
        "thigh_near",
    ]
    good = model.states0.copy()
    ch = chains["upper_arm_near"]

    def score(i, x):
        return tracker.cues[i].log_likelihood(x, feats)

    tracker._set_depth(feats, good, (ch.upper, ch.lower))
    assert refind_chain(model, ch, good, score, RefindParams())[0] is None
    bad = good.copy()
    c, s = np.cos(np.radians(70)), np.sin(np.radians(70))
    rot = np.array([[c, -s], [s, c]])
    shoulder = bad[ch.upper, 4:6].copy()
    for i in (ch.upper, ch.lower):
        m = rot @ bad[i, :4].reshape(2, 2)
        bad[i, :4] = m.ravel()
        bad[i, 4:6] = rot @ (bad[i, 4:6] - shoulder) + shoulder
    new, gain = refind_chain(model, ch, bad, score, RefindParams())
    assert new is not None and gain > 1.5
    lengths = model.lengths[[ch.upper, ch.lower]]
    ends_new, ends_true = model.part_ends(new), model.part_ends(good)
    for i, length in zip((ch.upper, ch.lower), lengths, strict=True):
        assert np.max(np.linalg.norm(ends_new[i] - ends_true[i], axis=1)) < 0.2 * length


@pytest.mark.parametrize("arm", [True, False])
def test_limb_grid_kernel_matches_numpy_twin_and_the_callback_search(short_clip, arm):
    """``_kernels.chain_grid_best`` (with a hand or foot carried along) gives
    its twin's best configuration, and the tracker's search through it the
    same result as through the part likelihoods (``refind_chain`` without
    ``grid``)."""
    from walker.body_tracking.refind import RefindParams, limb_chains, refind_chain

    truth, frames = short_clip
    tracker = BodyTracker(TrackerParams(n_parts=14), np.random.default_rng(0))
    tracker.initialize(frames[0], truth.joints_at(0), 1, float(truth.shape(0).height))
    model = tracker.model
    ch = [c for c in limb_chains(model) if (c.kind == "arm") == arm][0]
    assert ch.descendants
    feats = compute_features(frames[3])
    bad = model.states0.copy()
    moved = (ch.upper, ch.lower, *ch.descendants)
    bad[list(moved), 4] += 9.0  # the limb shifted off its place
    tracker._set_depth(feats, bad, moved)
    packed = tracker._packed()
    grid = tracker._grid_search(packed, feats, arm)
    hang, bend = np.radians(np.arange(-180.0, 180.0, 15.0)), np.radians(np.arange(0.0, 141, 10))
    joint = bad[ch.upper, 4:6]
    lengths = tuple(model.lengths[[ch.upper, ch.lower]])
    floor = float(tracker._hidden[ch.lower]) + 2.0
    args = (hang, bend, lengths, joint, (0.1, 0.3), 0.8, floor, moved, bad)
    fast = grid(*args)
    tracker.grid_kernel = _kernels.chain_grid_best_ref
    ref = tracker._grid_search(packed, feats, arm)(*args)
    assert np.isfinite(fast[0])
    np.testing.assert_allclose(fast, ref, rtol=1e-6, atol=1e-6)
    tracker.grid_kernel = _kernels.chain_grid_best

    def score(i, x):
        return tracker.cues[i].log_likelihood(x, feats)

    def looks(i, x):
        return tracker._looks(i, x, feats)

    common = (model, ch, bad, score, RefindParams(only_lost=False), tracker._hidden, looks)
    by_kernel = refind_chain(*common, grid=grid)
    by_calls = refind_chain(*common)
    assert by_kernel[0] is not None and by_calls[0] is not None
    np.testing.assert_allclose(by_kernel[0], by_calls[0], rtol=1e-9, atol=1e-9)
    assert by_kernel[1] == pytest.approx(by_calls[1], abs=1e-9)


def test_a_weak_limb_is_searched_though_not_lost(short_clip):
    """``RefindParams.weak_drop``: a limb whose lower part is seen (it beats
    the hidden hypothesis) is left alone, unless it scores ``weak_drop`` below
    a well-seen lower part (``reference``); then it is searched and put back."""
    from walker.body_tracking.refind import RefindParams, limb_chains, refind_chain

    truth, frames = short_clip
    tracker = BodyTracker(TrackerParams(), np.random.default_rng(0))
    tracker.initialize(frames[0], truth.joints_at(0), 1, float(truth.shape(0).height))
    model = tracker.model
    feats = compute_features(frames[0])
    ch = next(c for c in limb_chains(model) if model.names[c.upper] == "upper_arm_near")
    tracker._set_depth(feats, model.states0, (ch.upper, ch.lower))

    def score(i, x):
        return tracker.cues[i].log_likelihood(x, feats)

    bad = model.states0.copy()
    c, s = np.cos(np.radians(70)), np.sin(np.radians(70))
    rot = np.array([[c, -s], [s, c]])
    shoulder = bad[ch.upper, 4:6].copy()
    for i in (ch.upper, ch.lower):
        bad[i, :4] = (rot @ bad[i, :4].reshape(2, 2)).ravel()
        bad[i, 4:6] = rot @ (bad[i, 4:6] - shoulder) + shoulder
    now = float(score(ch.lower, bad[ch.lower][None])[0])
    seen = np.full(len(model), now - 100.0)  # the lower part beats "hidden" by far
    prm = RefindParams()
    assert prm.weak_drop is not None
    strong = now + prm.weak_drop - 1.0  # within weak_drop of a well-seen part
    weak = now + prm.weak_drop + 1.0
    assert refind_chain(model, ch, bad, score, prm, hidden=seen, reference=strong)[0] is None
    off = RefindParams(weak_drop=None)
    assert refind_chain(model, ch, bad, score, off, hidden=seen, reference=weak)[0] is None
    new, gain = refind_chain(model, ch, bad, score, prm, hidden=seen, reference=weak)
    assert new is not None and gain > 1.5
    ends_new, ends_true = model.part_ends(new), model.part_ends(model.states0)
    length = model.lengths[ch.lower]
    assert np.max(np.linalg.norm(ends_new[ch.lower] - ends_true[ch.lower], axis=1)) < 0.2 * length


def test_limbs_are_held_to_their_length_times_the_torso_scale(short_clip):
    """Every part but the torso has its scale term against its first-frame
    length times the torso's scale change; the limb search builds its
    candidates at those lengths."""
    from walker.body_tracking import _kernels
    from walker.body_tracking.refind import RefindParams, limb_chains, refind_chain

    truth, frames = short_clip
    tracker = BodyTracker(TrackerParams(), np.random.default_rng(0))
    tracker.initialize(frames[0], truth.joints_at(0), 1, float(truth.shape(0).height))
    model = tracker.model
    states = model.states0.copy()
    t = model.index["torso"]
    states[t, :4] *= 1.1  # the torso 10 % longer (a zoom)
    assert tracker.torso_scale(states) == pytest.approx(1.1)
    tracker._follow_torso_scale(states)
    lengths = np.array([c.params[_kernels.P_LENGTH] for c in tracker.cues])
    others = np.arange(len(model)) != t
    np.testing.assert_allclose(lengths[others], 1.1 * model.lengths[others])
    assert lengths[t] == pytest.approx(model.lengths[t])
    sigma = TrackerParams().limb_scale_sigma
    assert tracker.cues[1].params[_kernels.P_INV_SCALE2] == pytest.approx(sigma**-2)
    # the search's candidates have the lengths it is given
    ch = next(c for c in limb_chains(model) if model.names[c.upper] == "upper_arm_near")
    feats = compute_features(frames[0])
    tracker._set_depth(feats, model.states0, (ch.upper, ch.lower))
    want = (0.8 * model.lengths[ch.upper], 0.8 * model.lengths[ch.lower])
    new, _ = refind_chain(
        model,
        ch,
        model.states0,
        lambda i, x: tracker.cues[i].log_likelihood(x, feats),
        RefindParams(margin=-np.inf, only_lost=False),
        lengths=want,
    )
    assert new is not None
    got = [float(np.hypot(new[i, 0], new[i, 2])) for i in (ch.upper, ch.lower)]
    np.testing.assert_allclose(got, want)


def test_the_limb_search_also_tries_the_first_frame_lengths(short_clip):
    """``RefindParams.first_lengths``: when the torso's length (and with it
    every limb's expected length) is off, the search also builds its
    candidates at the limbs' first-frame lengths and keeps the better."""
    from dataclasses import replace

    from walker.body_tracking import _kernels
    from walker.body_tracking.refind import RefindParams, limb_chains, refind_chain

    truth, frames = short_clip
    tracker = BodyTracker(TrackerParams(), np.random.default_rng(0))
    tracker.initialize(frames[0], truth.joints_at(0), 1, float(truth.shape(0).height))
    model = tracker.model
    ch = next(c for c in limb_chains(model) if model.names[c.upper] == "upper_arm_near")
    first = (float(model.lengths[ch.upper]), float(model.lengths[ch.lower]))
    assert tracker._chain_lengths(ch) == [pytest.approx(first)]  # the same: searched once
    states = model.states0.copy()
    states[model.index["torso"], :4] *= 1.1  # the torso's estimate 10 % too long
    tracker._follow_torso_scale(states)
    options = tracker._chain_lengths(ch)
    assert options == [pytest.approx((1.1 * first[0], 1.1 * first[1])), pytest.approx(first)]
    feats = compute_features(frames[0])
    tracker._set_depth(feats, model.states0, (ch.upper, ch.lower))
    prm = RefindParams(margin=-np.inf, only_lost=False)
    new, _ = refind_chain(
        model,
        ch,
        model.states0,
        lambda i, x: tracker.cues[i].log_likelihood(x, feats),
        prm,
        lengths=options,
    )
    assert new is not None
    got = [float(np.hypot(new[i, 0], new[i, 2])) for i in (ch.upper, ch.lower)]
    np.testing.assert_allclose(got, first)  # the true lengths fit frame 0 better
    assert tracker.cues[ch.upper].params[_kernels.P_LENGTH] == pytest.approx(1.1 * first[0])
    off = replace(tracker.params, refind=replace(prm, first_lengths=None))
    tracker.params = off
    assert len(tracker._chain_lengths(ch)) == 1


def test_shoulders_and_hips_per_side_for_a_body_seen_from_the_front():
    """Given both sides' shoulder and hip points (a body facing the camera),
    each arm and leg hangs from its own; without them, from the one point."""
    j = truth_joints(forward_kinematics(BodyShape(200.0), Pose(160.0, 150.0, np.zeros(12)), 1))
    side = BodyModel(j)
    assert {e[2] for e in side.edges} >= {"shoulder", "hip"}
    front = dict(j)
    for k, dx in (("near", -20.0), ("far", 20.0)):
        front[f"shoulder_{k}"] = j["shoulder"] + [dx, 0.0]
        front[f"hip_{k}"] = j["hip"] + [0.6 * dx, 0.0]
    m = BodyModel(front)
    joints = {e[2] for e in m.edges}
    assert {"shoulder_near", "shoulder_far", "hip_near", "hip_far"} <= joints
    assert not joints & {"shoulder", "hip"}
    ends = m.part_ends(m.states0)
    np.testing.assert_allclose(ends[m.index["upper_arm_far"], 0], front["shoulder_far"])
    np.testing.assert_allclose(ends[m.index["thigh_near"], 0], front["hip_near"])
    pts = m.joint_points(m.states0)
    np.testing.assert_allclose(pts["shoulder_near"], front["shoulder_near"], atol=1e-9)


def test_capture_frames_are_enlarged_to_the_reference_height(short_clip, monkeypatch):
    """A small walker's frames are enlarged (at most 4 x) so that the body is
    the tracker's reference height; the start is the pose given either way."""
    import walker.body_tracking.capture_hook as hook

    truth, frames = short_clip
    seen = []
    real = hook.BodyTracker.initialize

    def spy(self, frame, joints, direction=1, body_height=None):
        seen.append((frame.shape[:2], body_height))
        return real(self, frame, joints, direction, body_height)

    monkeypatch.setattr(hook.BodyTracker, "initialize", spy)
    h = float(truth.shape(0).height)  # 110 px
    m = 2
    args = (frames[:m], truth.torso[:m], np.full(m, h), 1, truth.angles[0])
    out = hook.svmap_span_angles(*args, params=TrackerParams(n_samples=10))
    assert seen[-1][1] == pytest.approx(200.0)
    assert seen[-1][0] == tuple(round(200.0 / h * d) for d in frames[0].shape[:2])
    np.testing.assert_allclose(out[0, :6], truth.angles[0, :6], atol=1e-6)
    hook.svmap_span_angles(*args, params=TrackerParams(n_samples=10), upscale_to=0)
    assert seen[-1] == (frames[0].shape[:2], pytest.approx(h))


def _torso_search_setup(short_clip):
    """The model at the short clip's first frame and a part score with the
    depth map of every part but the torso (as the torso search sees it)."""
    truth, frames = short_clip
    tracker = BodyTracker(TrackerParams(), np.random.default_rng(0))
    tracker.initialize(frames[0], truth.joints_at(0), 1, float(truth.shape(0).height))
    model = tracker.model
    feats = compute_features(frames[0])
    tracker._set_depth(feats, model.states0, (model.index["torso"],))

    def score(k, x):
        return tracker.cues[k].log_likelihood(x, feats)

    return model, score


def test_refind_torso_puts_a_turned_torso_back(short_clip):
    """A torso turned 12 degrees about its neck and shifted 4 px is found
    again by the torso search (head and limbs follow its joint points)."""
    from walker.body_tracking.refind import RefindParams, refind_torso

    model, score = _torso_search_setup(short_clip)
    i = model.index["torso"]
    good = model.states0.copy()
    assert refind_torso(model, good, score, RefindParams(), 110 / 200)[0] is None
    bad = good.copy()
    neck = bad[i, 4:6] + bad[i, [0, 2]]
    c, s = np.cos(np.radians(12)), np.sin(np.radians(12))
    rot = np.array([[c, -s], [s, c]])
    bad[i, :4] = (rot @ bad[i, :4].reshape(2, 2)).ravel()
    bad[i, 4:6] = rot @ (bad[i, 4:6] - neck) + neck + [4.0, 0.0]
    new, gain = refind_torso(model, bad, score, RefindParams(), 110 / 200)
    assert new is not None and gain > 3.0
    ends = model.part_ends(new)[i]
    np.testing.assert_allclose(ends, model.part_ends(good)[i], atol=0.1 * model.lengths[i])


def test_torso_search_runs_on_a_drop_against_its_running_level(short_clip):
    """With a running level the torso is searched only when its log phi is
    also ``torso_level_drop`` below that level (and counted in the stats);
    the first frame's rule still applies first."""
    from walker.body_tracking.refind import RefindParams, refind_torso

    model, score = _torso_search_setup(short_clip)
    i = model.index["torso"]
    bad = model.states0.copy()
    bad[i, 4:6] += [5.0, 0.0]
    now = float(score(i, bad[i][None])[0])
    prm = RefindParams()
    first = now + 2 * prm.torso_drop  # the first frame's rule holds
    stats: dict[str, int] = {}
    held = refind_torso(model, bad, score, prm, 110 / 200, first, now + 0.1, stats)
    assert held == (None, 0.0) and stats == {}  # no drop against the level
    new, gain = refind_torso(model, bad, score, prm, 110 / 200, first, now + 5.0, stats)
    assert new is not None and gain > prm.torso_margin and stats == {"torso_searches": 1}
    # the first frame's rule alone keeps it from searching
    assert refind_torso(model, bad, score, prm, 110 / 200, now, now + 5.0)[0] is None


def test_failing_frames_are_printed_as_ranges():
    from walker.body_tracking.reference import failing_ranges

    errs = {1: 10.0, 2: 50.0, 3: 60.0, 4: 5.0, 7: 70.0, 8: float("nan")}
    assert failing_ranges(errs, 100.0) == "2-3, 7-8"
    assert failing_ranges({1: 1.0}, 100.0) == "none"


def test_refind_torso_reaims_the_limbs_and_scores_them(short_clip):
    """A torso shifted 6 px with everything hanging from it is put back; each
    upper limb keeps its distal end (elbow, knee) and starts at the torso's
    new joint point, the parts below stay, and the head follows the neck
    (the children's scores are part of the candidates' scores)."""
    from dataclasses import replace

    from walker.body_tracking.refind import RefindParams, refind_torso

    model, score = _torso_search_setup(short_clip)
    i = model.index["torso"]
    good = model.states0.copy()
    bad = good.copy()
    bad[:, 4:6] += [6.0, 0.0]  # the whole body shifted: the legs' lower parts stay
    for name in ("shank_near", "shank_far", "forearm_near", "forearm_far"):
        bad[model.index[name]] = good[model.index[name]]
    ends_bad = model.part_ends(bad)
    new, gain = refind_torso(model, bad, score, RefindParams(), 110 / 200)
    assert new is not None and gain > 3.0
    ends = model.part_ends(new)
    np.testing.assert_allclose(ends[i], model.part_ends(good)[i], atol=0.1 * model.lengths[i])
    for name in ("thigh_near", "thigh_far", "upper_arm_near", "upper_arm_far"):
        k = model.index[name]
        np.testing.assert_allclose(ends[k, 1], ends_bad[k, 1], atol=1e-6)  # distal end kept
        joint = model.specs[k].joint
        tq = np.asarray(model.templates[i].joints[joint])
        np.testing.assert_allclose(ends[k, 0], apply_state(new[i], tq), atol=1e-6)
    for name in ("shank_near", "shank_far", "forearm_near", "forearm_far"):
        k = model.index[name]
        np.testing.assert_array_equal(new[k], bad[k])
    h = model.index["head"]
    nq = np.asarray(model.templates[i].joints["neck"])
    neck_move = apply_state(new[i], nq) - apply_state(bad[i], nq)
    np.testing.assert_allclose(new[h, 4:6] - bad[h, 4:6], neck_move, atol=1e-6)
    np.testing.assert_allclose(new[h, :4], bad[h, :4])  # shifted, not turned
    # the same search without the children's scores and without the re-aim
    # still finds the torso (the old behaviour: everything shifted)
    old = replace(RefindParams(), torso_reaim=False, torso_children=False)
    new2, _ = refind_torso(model, bad, score, old, 110 / 200)
    assert new2 is not None
    k = model.index["thigh_near"]
    np.testing.assert_allclose(new2[k, :4], bad[k, :4])


def test_refind_hang_limit_keeps_the_upper_part_near_straight_down(short_clip):
    """With ``hang_limit`` the limb search never puts an upper part further
    than that from straight down, whatever the scores say."""
    from walker.body_tracking.refind import RefindParams, hang_angles, limb_chains, refind_chain

    model, _ = _torso_search_setup(short_clip)  # only the model is used
    chain = next(c for c in limb_chains(model) if model.names[c.upper] == "upper_arm_near")
    up = model.index["upper_arm_near"]
    # an upper arm whose evidence is only where it points straight up
    target = 150.0

    def score(i, x):
        if i != chain.upper:
            return np.zeros(len(x))
        h = np.degrees(np.arctan2(x[:, 0], x[:, 2]))
        return -np.abs((h - target + 180) % 360 - 180) / 10.0

    prm = RefindParams(only_lost=False, angle_sigma=1e6, margin=0.0)
    new, _ = refind_chain(model, chain, model.states0, score, prm)
    assert new is not None and abs(np.degrees(hang_angles(model, new, [up])[0])) > 120
    limited = RefindParams(only_lost=False, angle_sigma=1e6, margin=0.0, hang_limit=60.0)
    new, _ = refind_chain(model, chain, model.states0, score, limited)
    assert new is not None and abs(np.degrees(hang_angles(model, new, [up])[0])) <= 60.0 + 1e-6


def test_refind_joint_ranges_keep_the_shoulder_in_its_range(short_clip):
    """With ``joint_ranges`` the limb search never puts an upper arm outside
    the shoulder's range against the torso (here: raised 120 degrees
    backwards, where the only evidence is), whatever the scores say."""
    from walker.body_tracking.refind import RefindParams, limb_chains, refind_chain

    model, _ = _torso_search_setup(short_clip)  # only the model is used
    chain = next(c for c in limb_chains(model) if model.names[c.upper] == "upper_arm_near")
    target = -120.0

    def score(i, x):
        if i != chain.upper:
            return np.zeros(len(x))
        h = np.degrees(np.arctan2(model.direction * x[:, 0], x[:, 2]))
        return -np.abs((h - target + 180) % 360 - 180) / 10.0

    prm = RefindParams(only_lost=False, angle_sigma=1e6, margin=0.0, joint_ranges=())
    new, _ = refind_chain(model, chain, model.states0, score, prm)
    assert new is not None and model.angles_deg(new)["shoulder_near"] < -100
    ranged = RefindParams(
        only_lost=False, angle_sigma=1e6, margin=0.0, joint_ranges=(("arm", -60.0, 180.0),)
    )
    new, _ = refind_chain(model, chain, model.states0, score, ranged)
    assert new is not None and -60.0 - 1e-6 <= model.angles_deg(new)["shoulder_near"] < -40


def test_refind_partner_prior_lets_a_far_arm_follow_its_raised_partner(short_clip):
    """``RefindParams.partner_prior``: the far arm hangs, its evidence is only
    where the near arm is raised (150 deg, both arms up together); with the
    angle prior centred on the far arm alone the gain (4) does not pay for a
    150 deg move (about 11), with the partner's angles as a second centre it
    does; with the partner hanging (under ``partner_raise``) it does not."""
    from dataclasses import replace

    from walker.body_tracking.refind import (
        RefindParams,
        chain_states,
        hang_angles,
        limb_chains,
        refind_chain,
    )

    model, _ = _torso_search_setup(short_clip)  # only the model is used
    chains = {model.names[c.upper]: c for c in limb_chains(model)}
    far, near = chains["upper_arm_far"], chains["upper_arm_near"]
    target = np.radians(150.0)
    sgn = model.direction
    states = model.states0.copy()
    joint = states[near.upper, 4:6]
    lengths = tuple(float(np.hypot(states[k, 0], states[k, 2])) for k in (near.upper, near.lower))
    up, lo = chain_states(joint, np.array([target]), np.array([0.0]), lengths, sgn, "arm")
    raised = states.copy()
    raised[near.upper], raised[near.lower] = up[0], lo[0]

    def score(i, x):
        if i not in (far.upper, far.lower):
            return np.zeros(len(x))
        h = np.arctan2(sgn * x[:, 0], x[:, 2])
        return 2.0 * np.exp(-(((h - target + np.pi) % (2 * np.pi) - np.pi) ** 2) / 0.01)

    prm = RefindParams(only_lost=False, margin=1.0, joint_ranges=())
    alone = replace(prm, partner_prior=False)
    assert refind_chain(model, far, raised, score, alone, partner=near)[0] is None
    new, gain = refind_chain(model, far, raised, score, prm, partner=near)
    assert new is not None and gain > 1.0
    got = np.degrees(hang_angles(model, new, [far.upper, far.lower]))
    np.testing.assert_allclose(got, 150.0, atol=8.0)
    assert refind_chain(model, far, states, score, prm, partner=near)[0] is None


def test_limb_grid_kernel_prior_takes_the_nearest_centre(short_clip):
    """``_kernels.chain_grid_best`` with two prior centres equals its twin,
    and equals the better of the two one-centre runs."""
    truth, frames = short_clip
    tracker = BodyTracker(TrackerParams(), np.random.default_rng(0))
    tracker.initialize(frames[0], truth.joints_at(0), 1, float(truth.shape(0).height))
    model = tracker.model
    from walker.body_tracking.refind import limb_chains

    ch = [c for c in limb_chains(model) if c.kind == "arm"][0]
    feats = compute_features(frames[3])
    st = model.states0
    moved = (ch.upper, ch.lower, *ch.descendants)
    tracker._set_depth(feats, st, moved)
    packed = tracker._packed()
    hang, bend = np.radians(np.arange(-180.0, 180.0, 15.0)), np.radians(np.arange(0.0, 141, 10))
    lengths = tuple(model.lengths[[ch.upper, ch.lower]])
    floor = float(tracker._hidden[ch.lower]) + 2.0
    centres = np.array([[0.1, 0.3], [2.5, 2.7]])

    def run(kernel, angles):
        tracker.grid_kernel = kernel
        grid = tracker._grid_search(packed, feats, True)
        return grid(hang, bend, lengths, st[ch.upper, 4:6], angles, 0.8, floor, moved, st)

    fast = run(_kernels.chain_grid_best, centres)
    np.testing.assert_allclose(fast, run(_kernels.chain_grid_best_ref, centres), atol=1e-6)
    one = [run(_kernels.chain_grid_best, c) for c in centres]
    assert fast[0] == pytest.approx(max(o[0] for o in one), abs=1e-9)
    tracker.grid_kernel = _kernels.chain_grid_best


def test_bench_keeps_each_frames_least_time():
    from walker.body_tracking.bench import least_per_frame

    a = np.array([1.0, 5.0, 1.0, 1.0])  # one frame hit by the load
    b = np.array([4.0, 1.0, 1.0, 1.0])  # another frame hit
    assert least_per_frame([a, b]) == pytest.approx(1.0)
    assert min(a.mean(), b.mean()) == pytest.approx(1.75)  # the least whole run keeps a hit


def test_bench_counts_the_annealers_image_samples(short_clip):
    """``bench.sample_counts`` (session 14: the cost per part): every part is
    scored 21 x K + K + 1 times a frame (the sweeps' samples, the particles,
    the final mean), and a part behind another reads fewer image samples
    than its 39 template points."""
    from dataclasses import replace

    from walker.body_tracking.bench import sample_counts

    truth, frames = short_clip
    prm = TrackerParams(n_parts=10, n_samples=20)
    c = sample_counts(frames[:4], truth, prm, warmup=1)
    assert c["evaluations"] == 10 * (21 * 20 + 20 + 1)
    assert c["points"] == 39
    assert 0.0 < c["samples_per_evaluation"] < 39.0
    seen = sample_counts(frames[:4], truth, replace(prm, occlusion=False), warmup=1)
    assert seen["samples_per_evaluation"] > c["samples_per_evaluation"]


def test_the_limb_search_scores_the_hand_it_carries(short_clip):
    """``RefindParams.score_descendants``: with 14 parts the arm's search also
    scores the hand where each candidate puts it (moved rigidly with the
    forearm, as :func:`refind._rigid` does one at a time); ``stats`` counts
    the searches made."""
    from walker.body_tracking.refind import (
        RefindParams,
        _rigid,
        _rigid_many,
        limb_chains,
        refind_chain,
    )

    rng = np.random.default_rng(0)
    old, x, new = rng.normal(size=6), rng.normal(size=6), rng.normal(size=(5, 6))
    np.testing.assert_allclose(_rigid_many(old, new, x), [_rigid(old, n, x) for n in new])
    truth, frames = short_clip
    tracker = BodyTracker(TrackerParams(n_parts=14), np.random.default_rng(0))
    tracker.initialize(frames[0], truth.joints_at(0), 1, float(truth.shape(0).height))
    model = tracker.model
    ch = next(c for c in limb_chains(model) if model.names[c.upper] == "upper_arm_near")
    assert [model.names[d] for d in ch.descendants] == ["hand_near"]
    feats = compute_features(frames[0])
    tracker._set_depth(feats, model.states0, (ch.upper, ch.lower, *ch.descendants))
    calls: list[int] = []

    def score(i, xs):
        calls.append(i)
        return tracker.cues[i].log_likelihood(xs, feats)

    stats: dict[str, int] = {}
    prm = RefindParams(margin=-np.inf, only_lost=False)
    refind_chain(model, ch, model.states0, score, prm, stats=stats)
    assert ch.descendants[0] in calls and stats == {"limb_searches": 1}
    calls.clear()
    off = RefindParams(margin=-np.inf, only_lost=False, score_descendants=False)
    refind_chain(model, ch, model.states0, score, off, stats=stats)
    assert ch.descendants[0] not in calls and stats == {"limb_searches": 2}


def test_track_body_auto_start_uses_the_walk_hang_limit():
    """``walker track-body``: ``--init auto`` (a walker) keeps the limb search
    within ``AUTO_HANG_LIMIT`` of straight down; an INIT.json start searches
    the full circle; ``--hang-limit`` overrides both, ``none`` the full circle."""
    import argparse

    from walker.body_tracking.track import AUTO_HANG_LIMIT, add_cli_arguments, params_from_args

    ap = argparse.ArgumentParser()
    add_cli_arguments(ap)

    def limit(*argv: str):
        prm = params_from_args(ap.parse_args(["v.mp4", *argv]))
        return "off" if prm.refind is None else prm.refind.hang_limit

    assert limit() == AUTO_HANG_LIMIT == 60.0
    assert limit("--init", "start.json") is None
    assert limit("--hang-limit", "none") is None
    assert limit("--init", "start.json", "--hang-limit", "45") == 45.0
    assert limit("--no-refind") == "off"
    with pytest.raises(SystemExit):
        ap.parse_args(["v.mp4", "--hang-limit", "-5"])


def test_direction_vote_prefers_the_direction_whose_angles_are_in_range():
    """A walking pose's knee and elbow read at its own direction are in their
    ranges (a vote against turning round); the same picture read the other
    way (every angle negated) votes for turning round; a part the tracker
    sees as hidden has no say, and one angle's vote is clipped."""
    from walker.body_tracking.model import direction_vote

    prm = TrackerParams()
    model = BodyModel(
        _pose_joints({"knee_near": 50.0, "elbow_near": 30.0, "hip_near": 20.0}, 1), 1, 150.0, 10
    )
    vis = np.ones(len(model))
    args = (prm.direction_ranges, model.index, vis, prm.direction_range_slack)
    ang = model.angles_deg(model.states0)
    assert direction_vote(ang, *args, prm.direction_vote_clip) < -40.0
    turned = {k: (None if v is None else -v) for k, v in ang.items()}
    assert direction_vote(turned, *args, prm.direction_vote_clip) > 40.0
    # the near shank and forearm hidden: the knee's and elbow's votes go
    hidden = vis.copy()
    hidden[[model.index["shank_near"], model.index["forearm_near"]]] = 0.0
    v = direction_vote(turned, prm.direction_ranges, model.index, hidden, 5.0, 30.0)
    assert abs(v) < 20.0
    # one angle's vote is at most the clip
    one = {"knee_near": -80.0}
    assert direction_vote(one, *args, 30.0) == pytest.approx(30.0)


@pytest.mark.parametrize("rule", ["ranges", "flexion"])
def test_tracker_turns_round_a_body_read_the_wrong_way(rule):
    """The tracker's facing direction turns round within a few frames when
    its states are a body walking the other way, and never while they are a
    body walking its way; ``direction_flip_deg=inf`` never turns round."""
    from walker.body_tracking.tracker import BodyTracker

    pose = {"knee_near": 50.0, "knee_far": 10.0, "elbow_near": 30.0, "elbow_far": 25.0}
    for truth_dir, flips in ((1, 0), (-1, 1)):
        for flip_deg in (6.0, np.inf):
            tr = BodyTracker(
                TrackerParams(direction_rule=rule, direction_flip_deg=flip_deg),
                np.random.default_rng(0),
            )
            tr.model = BodyModel(_pose_joints(pose, truth_dir), 1, 150.0, 10)
            tr._flexion, tr.direction_flips, tr.frame_index = 0.0, [], 0
            for _ in range(12):
                tr._check_direction(tr.model.states0, np.ones(len(tr.model)))
                tr.frame_index += 1
            want = flips if np.isfinite(flip_deg) else 0
            assert len(tr.direction_flips) == want
            assert tr.model.direction == (truth_dir if want else 1)
            if want:
                assert tr.direction_flips[0] <= 6


def test_torso_candidate_is_scored_with_its_legs_found_again(short_clip):
    """A torso turned 12 degrees about its neck with the near leg swung with
    it: the torso search's candidate at the truth, scored with the legs
    re-found from its hips by their grid (``_torso_with_legs``), replaces
    the estimate, torso and near knee back near the truth; the estimate's
    own torso as a candidate is refused (its legs' search is on both sides)."""
    from walker.body_tracking.refind import _torso_children

    truth, frames = short_clip
    tracker = BodyTracker(TrackerParams(), np.random.default_rng(0))
    tracker.initialize(frames[0], truth.joints_at(0), 1, float(truth.shape(0).height))
    model = tracker.model
    feats = compute_features(frames[0])
    i = model.index["torso"]
    good = model.states0.copy()
    neck = good[i, 4:6] + good[i, [0, 2]]
    c, s = np.cos(np.radians(12)), np.sin(np.radians(12))
    rot = np.array([[c, -s], [s, c]])
    bad = good.copy()
    for name in ("torso", "thigh_near", "shank_near"):
        k = model.index[name]
        bad[k, :4] = (rot @ bad[k, :4].reshape(2, 2)).ravel()
        bad[k, 4:6] = rot @ (bad[k, 4:6] - neck) + neck
    tracker._set_depth(feats, bad, (i,))
    ll = tracker.cues[i].log_likelihood(np.stack([bad[i], good[i]]), feats)
    moved = _torso_children(model, bad, good[i][None], True)
    keep = [(float(ll[1] - ll[0]), good[i], {j: x[0] for j, x in moved.items()})]
    new, gain = tracker._torso_with_legs(bad, feats, keep)
    assert new is not None and gain > tracker.params.refind.torso_margin
    ends, ends_good = model.part_ends(new), model.part_ends(good)
    np.testing.assert_allclose(ends[i], ends_good[i], atol=1e-6)
    k = model.index["shank_near"]
    lk = model.lengths[k]
    assert np.linalg.norm(ends[k, 0] - ends_good[k, 0]) < 0.2 * lk  # the knee found again
    moved = _torso_children(model, bad, bad[i][None], True)
    # the estimate's own torso: its legs' search counts on both sides
    same = [(0.0, bad[i], {j: x[0] for j, x in moved.items()})]
    assert tracker._torso_with_legs(bad, feats, same)[0] is None
