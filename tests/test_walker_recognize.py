"""Posture recognition (walker.recognize): planted poses, lines and a synthetic scene."""

from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from walker import _kernels as k
from walker.body import ANGLE_NAMES, PART_NAMES, BodyShape, Pose
from walker.gait import WalkingModel
from walker.recognize import (
    LineFit,
    MatchSettings,
    RecognitionResult,
    distance_phase_maps,
    edge_features,
    edge_similarity,
    fit_pose_line,
    match_features,
    model_bank,
    placement_from_boxes,
    recognition_angles,
    recognize_poses,
    recognize_walk,
    resolve_half_cycle,
)
from walker.render import render_silhouette, render_textured
from walker.synth import STANDARD_WALKER_SCENES, generate_truth, render_frames

FAR_SHADE = {n: 0.72 for n in PART_NAMES if n.endswith("_far")}


def circ(a, b, period=1.0):
    """Signed circular difference a - b, in [-period/2, period/2)."""
    return (np.asarray(a) - b + period / 2) % period - period / 2


@pytest.fixture(scope="module")
def cgm23():
    return WalkingModel.load("cgm23")


# --------------------------------------------------------------------------- kernels vs NumPy twins


def _random_problem(rng, n_scale=2, n_pose=5, h=20, w=24, n_data=60):
    md = rng.uniform(0.0, 8.0, (n_scale, n_pose, h, w)).astype(np.float32)
    mp = rng.uniform(0.0, np.pi, (n_scale, n_pose, h, w)).astype(np.float32)
    counts = rng.integers(10, 40, n_scale * n_pose)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    mx = rng.integers(0, w, offsets[-1]).astype(np.int32)
    my = rng.integers(0, h, offsets[-1]).astype(np.int32)
    mo = rng.uniform(0, np.pi, offsets[-1]).astype(np.float32)
    xs = rng.integers(0, w, n_data).astype(np.int32)
    ys = rng.integers(0, h, n_data).astype(np.int32)
    os_ = rng.uniform(0, np.pi, n_data).astype(np.float32)
    dd = rng.uniform(0.0, 8.0, (h, w)).astype(np.float32)
    dp = rng.uniform(0.0, np.pi, (h, w)).astype(np.float32)
    return (xs, ys, os_, n_data + 7, dd, dp, md, mp, mx, my, mo, offsets)


def test_candidate_score_matches_numpy_twin():
    rng = np.random.default_rng(5)
    args = _random_problem(rng)
    for s in range(2):
        for p in range(5):
            for tx, ty in [(0, 0), (2, -1), (-3, 3), (25, 0)]:
                got = k.candidate_score(*args, s, p, tx, ty, 0.25, 0.4, 0.3)
                ref = k.candidate_score_ref(*args, s, p, tx, ty, 0.25, 0.4, 0.3)
                assert_allclose(got, ref, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_align_poses_matches_numpy_twin(seed):
    rng = np.random.default_rng(seed)
    args = _random_problem(rng, n_scale=3)
    got = k.align_poses(*args, 1, 2, 0.2, 0.5, 0.5)
    ref = k.align_poses_ref(*args, 1, 2, 0.2, 0.5, 0.5)
    assert_allclose(got[0], ref[0], rtol=1e-12)
    for a, b in zip(got[1:], ref[1:], strict=True):
        assert_array_equal(a, b)
    assert np.all(np.abs(got[2]) <= 2) and np.all(np.abs(got[3]) <= 2)


def _packed_args(args, pad, inv_tau):
    """``_random_problem``'s arrays packed for ``align_poses_packed``."""
    from walker._kernels import matching as km

    xs, ys, os_, n_data, dd, dp, md, mp, mx, my, mo, offsets = args
    width = dd.shape[1] + 2 * pad
    return (
        km.flat_index(xs, ys, pad, width),
        os_,
        n_data,
        km.pack_data_maps(dd, dp, pad, inv_tau),
        km.pack_model_maps(md, mp, pad),
        km.flat_index(mx, my, pad, width),
        mo,
        offsets,
        md.shape[0],
        md.shape[1],
        width,
    )


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_align_poses_packed_equals_align_poses(seed):
    """The padded, interleaved maps give align_poses's scores bit for bit (edge pixels
    on the map's border shifted off it included) and its NumPy twin's to 1e-12."""
    from walker._kernels import matching as km

    rng = np.random.default_rng(seed)
    args = _random_problem(rng, n_scale=3, n_pose=6)
    for max_shift, pad in [(2, 2), (3, 3), (2, 4)]:
        for inv_tau, tol in [(0.2, 0.5), (0.25, 0.349)]:
            got = km.align_poses_packed(
                *_packed_args(args, pad, inv_tau), 1, max_shift, inv_tau, tol, 0.4
            )
            old = k.align_poses(*args, 1, max_shift, inv_tau, tol, 0.4)
            ref = k.align_poses_ref(*args, 1, max_shift, inv_tau, tol, 0.4)
            assert_array_equal(got[0], old[0])  # the same floats
            assert_allclose(got[0], ref[0], rtol=1e-12)
            for a, b, c in zip(got[1:], old[1:], ref[1:], strict=True):
                assert_array_equal(a, b)
                assert_array_equal(a, c)


def test_match_features_packed_equals_align_poses(cgm23):
    """match_features (the packed kernel) gives align_poses's result on a rendered frame."""
    from walker.recognize.matching import _kernel_args

    bank = model_bank(cgm23, 1)
    st = MatchSettings()
    edges = bank.edge_image(7, 0)
    shifted = np.zeros_like(edges)
    shifted[:-1, 3:] = edges[1:, :-3]
    feat = edge_features(shifted)
    got = match_features(feat, bank, st)
    old = k.align_poses(
        *_kernel_args(feat, bank, st), bank.unit_scale_index, int(st.max_shift),
        1.0 / st.truncate, st.orient_tol, st.reverse_weight,
    )  # fmt: skip
    for a, b in zip(got, old, strict=True):
        assert_array_equal(a, b)


def test_align_poses_finds_planted_offset(cgm23):
    bank = model_bank(cgm23, 1)
    edges = bank.edge_image(10)
    shifted = np.zeros_like(edges)
    shifted[1:, 2:] = edges[:-1, :-2]  # model moved by (tx, ty) = (2, 1)
    sim, si, tx, ty = match_features(edge_features(shifted), bank)
    assert int(np.argmax(sim)) == 10
    assert (si[10], tx[10], ty[10]) == (bank.unit_scale_index, 2, 1)
    assert sim[10] == pytest.approx(1.0)


# --------------------------------------------------------------------------- maps and similarity


def test_distance_and_phase_maps():
    e = np.zeros((30, 30), np.uint8)
    e[5:25, 10] = 255  # vertical line: gradient along x, orientation 0
    e[20, 15:25] = 255  # horizontal line: orientation pi/2
    o = np.zeros((30, 30), np.float32)
    o[20, 15:25] = np.pi / 2
    d, ph = distance_phase_maps(e, o)
    assert d[e > 0].max() == 0
    assert d[10, 13] == pytest.approx(3.0, abs=0.05)
    assert ph[10, 13] == 0.0
    assert ph[24, 20] == pytest.approx(np.pi / 2)
    d0, _ = distance_phase_maps(np.zeros((4, 4)), np.zeros((4, 4)))
    assert np.all(np.isinf(d0))


def test_edge_similarity_truncation_and_phase_filter():
    e = np.zeros((20, 20), np.uint8)
    e[5:15, 10] = 255
    o = np.zeros((20, 20), np.float32)
    d, ph = distance_phase_maps(e, o)
    assert edge_similarity(e, o, d, ph) == 1.0
    assert edge_similarity(e, o, d, ph, offset=(1, 0)) == pytest.approx(0.75)
    assert edge_similarity(e, o, d, ph, offset=(5, 0)) == 0.0  # beyond tau = 4
    # orientation modulo pi: the opposite gradient direction still matches
    assert edge_similarity(e, o + np.float32(np.pi), d, ph) == pytest.approx(1.0)
    # perpendicular edges are filtered out
    assert edge_similarity(e, o + np.float32(np.pi / 2), d, ph) == 0.0
    assert edge_similarity(np.zeros_like(e), o, d, ph) == 0.0


# --------------------------------------------------------------------------- planted poses


@pytest.mark.parametrize("direction", [1, -1])
def test_model_edge_image_is_recognised_exactly(cgm23, direction):
    """A model edge image in the canonical ROI scores 1 at its own pose, less elsewhere.

    The occluding contours differ between p and p + 0.5 (which limb is in
    front), so on exact model edges the half cycle is not ambiguous.
    """
    bank = model_bank(cgm23, direction)
    for j in range(0, bank.n_poses, 5):
        sim, si, tx, ty = match_features(edge_features(bank.edge_image(j)), bank)
        assert int(np.argmax(sim)) == j
        assert sim[j] == pytest.approx(1.0)
        assert (si[j], tx[j], ty[j]) == (bank.unit_scale_index, 0, 0)
        assert np.sort(sim)[-2] < 0.995


@pytest.mark.parametrize("direction", [1, -1])
def test_rendered_walker_pose_recognised_within_one_step(cgm23, direction):
    """A textured model walker at another scale is recognised within 1/P.

    Canny edges of a rendering do not tell p from p + 0.5 reliably; the
    half cycle comes from the depth cue (far limbs shaded as in walker.synth).
    """
    bank = model_bank(cgm23, direction)
    p_n = bank.n_poses
    height, u, v = 96.0, 100.3, 90.6
    bg = np.full((220, 200, 3), 200, np.uint8)
    poses = bank.poses[::4]
    frames = [
        render_textured(
            BodyShape(height), Pose(u, v, cgm23.angles([p])[0]), direction, bg, shade=FAR_SHADE
        )
        for p in poses
    ]
    res = recognize_poses(frames, np.tile([u, v], (len(frames), 1)), height, direction, bank=bank)
    assert np.all(np.abs(circ(res.pose_half, poses, 0.5)) <= 1.0 / p_n + 1e-9)
    assert np.all(np.abs(circ(res.best_pose, poses)) <= 1.0 / p_n + 1e-9)
    assert res.similarity.shape == (len(frames), p_n)
    assert np.all(np.abs(res.scale - 1.0) <= 0.051)


def test_recognize_poses_takes_features_computed_before(cgm23):
    """Features handed in (the capture's choice of the prior computes every third frame's)
    give the result of computing them there; a frame without one is computed."""
    from walker.recognize import data_features

    bank = model_bank(cgm23, 1)
    height, u, v = 96.0, 100.3, 90.6
    bg = np.full((220, 200, 3), 200, np.uint8)
    frames = [
        render_textured(BodyShape(height), Pose(u, v, cgm23.angles([p])[0]), 1, bg)
        for p in (0.1, 0.35, 0.6, 0.8)
    ]
    torso = np.tile([u, v], (len(frames), 1))
    st = MatchSettings()
    given = {i: data_features(frames[i], torso[i], height, bank.geometry, st) for i in (0, 2)}
    plain = recognize_poses(frames, torso, height, 1, bank=bank)
    reused = recognize_poses(frames, torso, height, 1, bank=bank, features=given)
    for name in ("similarity", "best_pose", "half_cycle_cue", "scale", "offset", "n_edges"):
        assert_array_equal(getattr(reused, name), getattr(plain, name))
    # they are used: frame 0's features handed in for frame 3 give frame 0's scores there
    swapped = recognize_poses(frames, torso, height, 1, bank=bank, features={3: given[0]})
    assert_array_equal(swapped.similarity[3], plain.similarity[0])
    assert_array_equal(swapped.similarity[:3], plain.similarity[:3])


def test_placement_from_boxes(cgm23):
    height, u, v = 90.0, 120.0, 80.0
    boxes, masks = [], []
    for p in (0.0, 0.3, 0.6):
        sil = render_silhouette(BodyShape(height), Pose(u, v, cgm23.angles([p])[0]), 1, (240, 160))
        ys, xs = np.nonzero(sil)
        boxes.append([xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1])
        masks.append(sil > 0)
    torso, heights = placement_from_boxes(boxes, masks)
    assert_allclose(heights, height, rtol=0.03)
    assert_allclose(torso[:, 0], u, atol=0.03 * height)
    assert_allclose(torso[:, 1], v, atol=0.03 * height)


# --------------------------------------------------------------------------- line fit (Eq. 9)


def _planted_poses(rng, n=150, period=33.7, phase=0.62, noise=0.012, outliers=0.2):
    frames = np.arange(n)
    poses = (phase + frames / period + rng.normal(0, noise, n)) % 1.0
    bad = rng.random(n) < outliers
    poses[bad] = rng.random(bad.sum())
    return frames, poses, bad


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_line_fit_recovers_period_and_phase(seed):
    rng = np.random.default_rng(seed)
    frames, poses, bad = _planted_poses(rng)
    fit = fit_pose_line(frames, poses)
    assert fit.period_frames == pytest.approx(33.7, rel=0.01)
    assert abs(circ(fit.phase, 0.62)) < 0.02
    assert np.mean(fit.inliers[~bad]) > 0.95
    assert not fit.half_cycle and np.isnan(fit.half_cycle_margin)


@pytest.mark.parametrize("seed", [0, 1])
def test_line_fit_modulo_half_cycle(seed):
    """30 % of the frames half a cycle off (near/far confusions), 20 % outliers."""
    rng = np.random.default_rng(seed)
    frames, poses, bad = _planted_poses(rng, period=41.0, phase=0.15)
    flip = (rng.random(poses.size) < 0.3) & ~bad
    poses[flip] = (poses[flip] + 0.5) % 1.0
    fit = fit_pose_line(frames, poses, half_cycle=True)
    assert fit.period_frames == pytest.approx(41.0, rel=0.01)
    assert abs(circ(fit.phase, 0.15)) < 0.02
    assert fit.half_cycle_source == "poses"
    assert 0.2 < fit.half_cycle_margin <= 1.0
    assert np.mean(fit.inliers[~bad]) > 0.95


def test_line_fit_weights_and_errors():
    rng = np.random.default_rng(7)
    frames, poses, bad = _planted_poses(rng, outliers=0.45)
    fit = fit_pose_line(frames, poses, weights=np.where(bad, 0.05, 1.0))
    assert fit.period_frames == pytest.approx(33.7, rel=0.01)
    with pytest.raises(ValueError):
        fit_pose_line(frames, poses[:-1])
    with pytest.raises(ValueError):
        fit_pose_line(frames, poses, weights=-np.ones(frames.size))
    with pytest.raises(ValueError):
        fit_pose_line(frames[:2], poses[:2])
    with pytest.raises(ValueError):
        fit_pose_line(frames, poses, half_cycle=True, period_range=(3.0, 50.0))


def test_line_events_follow_the_synth_convention():
    fit = LineFit(36.0, 0.1, np.ones(100, bool), np.zeros(100))
    # pose wraps at n = 0.9 * 36 = 32.4 and 68.4; passes 0.5 at 14.4, 50.4, 86.4
    assert fit.anchor_frames(100) == [32, 68]
    assert fit.complement_anchor_frames(100) == [14, 50, 86]
    assert fit.pose_at([0, 32.4])[0] == pytest.approx(0.1)
    assert abs(circ(fit.pose_at([32.4])[0], 0.0)) < 1e-9
    assert fit.flipped().phase == pytest.approx(0.6)


def test_resolve_half_cycle_uses_the_depth_cue():
    n, p_n = 60, 8
    frames = np.arange(n)
    truth = (0.3 + frames / 20.0) % 1.0
    poses = np.arange(p_n) / p_n
    half = np.round((truth % 0.5) * p_n) / p_n % 0.5
    # the depth cue favours pose_half where the truth is near it, else pose_half + 0.5
    cue = np.where(np.abs(circ(truth, half)) < 0.25, 5.0, -5.0)
    res = RecognitionResult(
        poses=poses,
        similarity=np.zeros((n, p_n)),
        best_pose=half,
        best_pose_edges=half,
        pose_half=half,
        half_cycle_cue=cue,
        half_peak=np.ones(n),
        confidence=np.ones(n),
        scale=np.ones(n),
        offset=np.zeros((n, 2)),
        n_edges=np.ones(n, dtype=np.int64),
        seconds=0.0,
    )
    wrong = LineFit(20.0, 0.8, np.ones(n, bool), np.zeros(n), half_cycle=True)
    fixed = resolve_half_cycle(wrong, res)
    assert fixed.phase == pytest.approx(0.3)
    assert fixed.half_cycle_margin == pytest.approx(1.0)
    assert fixed.half_cycle_source == "depth cue"
    # a few frames with a large wrong cue (labels off the data) against many
    # weak right ones: each frame's vote is capped, so the many decide
    loud = np.where(np.abs(circ(truth, half)) < 0.25, 3.0, -3.0)
    loud[::6] *= -15.0  # every sixth frame: 45 grey levels the wrong way
    res_loud = replace(res, half_cycle_cue=loud)
    fixed = resolve_half_cycle(wrong, res_loud)
    assert fixed.phase == pytest.approx(0.3)
    assert fixed.half_cycle_margin == pytest.approx((50 * 3 - 10 * 5) / (50 * 3 + 10 * 5))
    uncapped = resolve_half_cycle(wrong, res_loud, vote_cap=np.inf)
    assert uncapped.phase == pytest.approx(0.8)  # (the old sum: 10 x 45 outvote 50 x 3)
    # a depth cue that leans the wrong way (3 frames in 5: margin -0.2) and
    # clear edges the right way (+1): their mean (+0.4) decides
    sim = np.zeros((n, p_n))
    sim[np.arange(n), np.rint(truth * p_n).astype(int) % p_n] = 1.0
    leaning = cue * np.where(np.arange(n) % 5 < 3, -1.0, 1.0)
    both = resolve_half_cycle(wrong, replace(res, half_cycle_cue=leaning, similarity=sim))
    assert both.phase == pytest.approx(0.3) and both.half_cycle_source == "depth cue and edges"
    assert both.half_cycle_margin == pytest.approx(0.4)
    alone = resolve_half_cycle(wrong, replace(res, half_cycle_cue=leaning))  # (no edges)
    assert alone.phase == pytest.approx(0.8) and alone.half_cycle_source == "depth cue"
    # no cue at all: the edges decide; flat similarity means no evidence
    res0 = replace(res, half_cycle_cue=np.zeros(n))
    assert resolve_half_cycle(wrong, res0).half_cycle_source == "none"


# --------------------------------------------------------------------------- a synthetic scene


@pytest.fixture(scope="module")
def static_cam_90():
    spec = replace(STANDARD_WALKER_SCENES["static_cam"], n_frames=90)
    truth = generate_truth(spec)
    frames = list(render_frames(spec, truth))
    return spec, truth, frames


def test_static_cam_scene_period_phase_and_angles(static_cam_90, cgm23):
    """Ground-truth torso centre and body height as the ROI; 90 frames, 2.5 cycles.

    Measured: period 35.78 vs 35.79 frames (-0.04 %), phase 0.102 vs 0.100,
    anchors [32, 68] and complements [14, 50, 86] exactly as the truth.
    """
    spec, truth, frames = static_cam_90
    heights = spec.body_height * truth.arrays["zoom"]
    walk = recognize_walk(frames, truth.arrays["torso"], heights, spec.direction, spec.model)
    scene = truth.scene
    fit = walk.fit
    assert fit.period_frames == pytest.approx(scene["period_frames"], rel=0.03)
    assert abs(circ(fit.phase, scene["phase"])) < 0.05
    assert fit.half_cycle_source == "depth cue and edges" and fit.half_cycle_margin > 0.5
    # the line pose follows the true pose through every frame
    assert np.max(np.abs(circ(walk.pose, truth.arrays["pose"]))) < 0.05
    # per frame: most frames right modulo 0.5 and, with the depth cue, over the full cycle
    res = walk.result
    assert np.mean(np.abs(circ(res.pose_half, truth.arrays["pose"], 0.5)) < 0.04) > 0.9
    assert np.mean(np.abs(circ(res.best_pose, truth.arrays["pose"])) < 0.04) > 0.8
    for got, want in ((walk.anchor_frames, scene["anchor_frames"]),):
        assert len(got) == len(want) and np.all(np.abs(np.subtract(got, want)) <= 1)
    assert np.all(
        np.abs(np.subtract(walk.complement_anchor_frames, scene["complement_anchor_frames"])) <= 1
    )
    # recognition angles = the prior at the line pose
    assert set(walk.angles_deg) == set(ANGLE_NAMES)
    want = recognition_angles(cgm23, fit, len(frames))
    for name in ANGLE_NAMES:
        assert walk.angles_deg[name].shape == (len(frames),)
        assert_allclose(walk.angles_deg[name], want[name])
    knee_err = (
        walk.angles_deg["knee_near"] - truth.arrays["angles"][:, ANGLE_NAMES.index("knee_near")]
    )
    assert np.sqrt(np.mean(knee_err**2)) < 8.0
    meta = walk.to_meta()
    assert len(meta["pose"]) == len(frames) and "recognition_angles_deg" in meta


def test_recognition_is_robust_to_placement_errors(static_cam_90):
    """Torso centre off by up to 3 px and height by 4 %: the line is unchanged."""
    spec, truth, frames = static_cam_90
    rng = np.random.default_rng(3)
    n = len(frames)
    torso = truth.arrays["torso"] + rng.uniform(-3, 3, (n, 2))
    heights = spec.body_height * truth.arrays["zoom"] * rng.uniform(0.96, 1.04, n)
    walk = recognize_walk(frames, torso, heights, spec.direction, spec.model)
    assert walk.fit.period_frames == pytest.approx(truth.scene["period_frames"], rel=0.03)
    assert abs(circ(walk.fit.phase, truth.scene["phase"])) < 0.05


def test_recognize_poses_checks_inputs(cgm23):
    bank = model_bank(cgm23, 1)
    frame = np.zeros((60, 80), np.uint8)
    with pytest.raises(ValueError):
        recognize_poses([frame], [[1, 2], [3, 4]], 50.0, 1, bank=bank)
    with pytest.raises(ValueError):
        recognize_poses([frame], [[40, 30]], 50.0, -1, bank=bank)
    # a blank frame has no edges: similarity 0, confidence 0, no crash
    res = recognize_poses([frame], [[40, 30]], 50.0, 1, bank=bank, settings=MatchSettings())
    assert res.n_edges[0] == 0 and res.confidence[0] == 0.0
    assert np.all(res.similarity == 0)
