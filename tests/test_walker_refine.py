"""Edge refinement of the tracked angles (walker.hwta.refine): planted departures from the prior."""

import cv2
import numpy as np
import pytest

from walker.body import ANGLE_NAMES, BodyShape, Pose
from walker.gait import WalkingModel
from walker.hwta.refine import CHAINS, RefineSettings, outline_cost, refine_angles
from walker.render import render_textured
from walker.synth import clothing

_H = 90.0
_CENTRE = (100.0, 80.0)


def _frames(angles, height=_H):
    """Textured walker over a plain grey wall, rendered 4x supersampled."""
    ss = 4
    bg = np.full((170 * ss, 200 * ss, 3), 150, np.uint8)
    textures = clothing(np.random.default_rng(3))
    out = []
    for a in angles:
        big = render_textured(
            BodyShape(height * ss),
            Pose(_CENTRE[0] * ss + (ss - 1) / 2, _CENTRE[1] * ss + (ss - 1) / 2, a),
            1,
            bg,
            textures,
        )
        out.append(cv2.resize(big, (200, 170), interpolation=cv2.INTER_AREA))
    return out


@pytest.fixture(scope="module")
def planted():
    """A cycle in 16 frames whose knees bend 8 degrees more than the prior's all along."""
    wm = WalkingModel.load("cgm23")
    pose = np.arange(16) / 16.0
    prior = wm.angles(pose)
    true = prior.copy()
    for name in ("knee_near", "knee_far"):
        true[:, ANGLE_NAMES.index(name)] += 8.0
    return pose, prior, true, _frames(true)


def test_outline_cost_on_and_off_the_edges():
    dist = np.zeros((20, 20), np.float32)
    dist[:, 10:] = 10.0
    phase = np.zeros((20, 20), np.float32)
    xy = np.array([[[5.0, 5.0], [15.0, 5.0]]])
    c = outline_cost(xy, np.zeros((1, 2)), dist, phase, 4.0, np.deg2rad(20))
    assert c[0] == pytest.approx(8.0)  # one point on an edge, one truncated at 4 px
    # an edge of the wrong orientation does not count; a point off the ROI costs the most
    c = outline_cost(
        np.array([[[5.0, 5.0], [-3.0, 5.0]]]),
        np.full((1, 2), 1.2),
        dist,
        phase,
        4.0,
        np.deg2rad(20),
    )
    assert c[0] == pytest.approx(16.0)


def test_refine_recovers_a_planted_knee_departure(planted):
    pose, prior, true, frames = planted
    n = len(frames)
    st = RefineSettings(frame_step=1, scales=(), harmonics=1)
    res = refine_angles(frames, [_CENTRE] * n, _H, 1, prior, np.zeros((n, 2)), pose, settings=st)
    for name in ("knee_near", "knee_far"):
        j = ANGLE_NAMES.index(name)
        assert np.mean(res.correction[:, j]) == pytest.approx(8.0, abs=2.5), name
    before = np.sqrt(np.mean((prior - true) ** 2))
    after = np.sqrt(np.mean((res.angles - true) ** 2))
    assert after < 0.5 * before, (before, after)
    assert res.scale == 1.0


def test_refine_leaves_a_walker_on_the_prior_and_finds_the_height(planted):
    """Given heights 3 % too large, the refinement finds the scale; a walker who keeps to
    the prior gets almost no correction."""
    pose, prior, _, _ = planted
    frames = _frames(prior)
    n = len(frames)
    st = RefineSettings(frame_step=1, scale_frame_stride=1, harmonics=1)
    res = refine_angles(
        frames, [_CENTRE] * n, _H * 1.03, 1, prior, np.zeros((n, 2)), pose, settings=st
    )
    assert res.scale == pytest.approx(1 / 1.03, abs=0.012)
    assert np.sqrt(np.mean((res.angles - prior) ** 2)) < 1.5


def test_refine_extends_the_scales_past_their_end(planted):
    """Given heights 6 % too large, the best of the scales 0.96 / 0.99 / 1.02 is the
    lowest: the grid is extended below it and the scale found (about 1 / 1.06 = 0.943);
    without the extension it stays at 0.96, and the legs' cost is higher there."""
    from walker.hwta.refine import _grid_best

    pose, prior, _, _ = planted
    frames = _frames(prior)
    n = len(frames)
    args = (frames, [_CENTRE] * n, _H * 1.06, 1, prior, np.zeros((n, 2)), pose)
    st = RefineSettings(frame_step=2, scale_frame_stride=1, harmonics=1, vertical_shifts=())
    res = refine_angles(*args, settings=st)
    assert res.scale == pytest.approx(1 / 1.06, abs=0.012)
    k = int(np.argmin(res.scale_costs))
    assert len(res.scale_costs) in (4, 5) and 0 < k < len(res.scale_costs) - 1
    fixed = refine_angles(*args, settings=RefineSettings(**{**st.__dict__, "grid_extend": 0}))
    assert fixed.scale == pytest.approx(0.96)
    assert len(fixed.scale_costs) == 3
    # the grid grows only at the end where the least cost is, at most ``extend`` times
    calls = []

    def run(x):
        calls.append(x)
        return {"leg": (x - 0.8) ** 2}

    best, cost = _grid_best((0.96, 0.99, 1.02), run, 1.0, extend=2)
    assert calls == pytest.approx([0.96, 0.99, 1.02, 0.93, 0.90])
    assert best == pytest.approx(0.90) and cost.shape == (5,)
    calls.clear()
    best, _ = _grid_best((0.96, 0.99, 1.02), run, 1.0, extend=0)
    assert best == pytest.approx(0.96) and len(calls) == 3


def test_refine_finds_a_torso_placed_too_high(planted):
    """Given the torso 1 px above the walker's (1.07 canonical px), the model is moved
    down by part of it (the scales take the rest: a model up to 2 % taller), and the
    angles stay near the prior."""
    pose, prior, _, _ = planted
    frames = _frames(prior)
    n = len(frames)
    st = RefineSettings(frame_step=1, scale_frame_stride=1, harmonics=1)
    high = (_CENTRE[0], _CENTRE[1] - 1.0)
    res = refine_angles(frames, [high] * n, _H, 1, prior, np.zeros((n, 2)), pose, settings=st)
    assert 0.15 < res.vertical_shift < 1.5, res.vertical_shift
    assert 1.0 <= res.scale <= 1.021
    assert np.sqrt(np.mean((res.angles - prior) ** 2)) < 1.5


def test_outline_samples_the_straight_sides_of_each_capsule():
    """With ``side_spacing`` each capsule also has points on its two tangent sides, at
    its radius from the axis (a straight part: equal radii) with normals across it."""
    from walker.body import forward_kinematics
    from walker.hwta.refine import _Outline

    shape = BodyShape(96.0)
    pts = forward_kinematics(shape, Pose.from_angles(50.0, 50.0), 1)
    arcs = _Outline(shape, 1)
    xy0, _, part0 = arcs.points_of(pts, ["shank_near"])
    out = _Outline(shape, 1, side_spacing=1.5)
    xy, orient, part = out.points_of(pts, ["shank_near"])
    n_side = xy.shape[1] - xy0.shape[1]
    length = shape.parts["shank_near"].length
    assert n_side == 2 * int(length // 1.5)
    assert np.all(part == part[0])
    p0, p1 = (np.asarray(p, float).reshape(2) for p in pts.parts["shank_near"])
    axis = (p1 - p0) / np.linalg.norm(p1 - p0)
    side = xy[0, xy0.shape[1] :] - p0
    along = side @ axis
    across = np.abs(side @ np.array([-axis[1], axis[0]]))
    r0, r1 = shape.parts["shank_near"].r_start, shape.parts["shank_near"].r_end
    frac = along / np.linalg.norm(p1 - p0)
    assert np.all((frac > 0) & (frac < 1))
    # on the tangent of the two discs: about r0 + (r1 - r0) * frac from the axis
    assert np.allclose(across, r0 + (r1 - r0) * frac, atol=0.15 * abs(r0 - r1) + 1e-6)
    normal = np.array([-axis[1], axis[0]])
    d = np.abs(orient[0, xy0.shape[1] :] - np.mod(np.arctan2(normal[1], normal[0]), np.pi))
    assert np.all(np.minimum(d, np.pi - d) < 0.1)  # orientations modulo pi (the taper tilts them)


def test_far_arm_points_clear_of_the_other_parts():
    """The far arm's outline counts only where it is clear of the torso and the near arm
    (there it would find their edges); the rule keeps the points far from them."""
    from walker.body import PART_NAMES
    from walker.hwta.refine import _FrameOutline, _Outline

    wm = WalkingModel.load("cgm23")
    out = _Outline(BodyShape(96.0), 1, side_spacing=1.5)
    fo = _FrameOutline(out, Pose(60.0, 60.0, wm.angles(np.array([0.1]))[0]), (120, 130))
    parts = CHAINS["arm_far"][1]
    arm = np.isin(fo.part, [PART_NAMES.index(p) for p in parts])
    clear = fo.clear_of_others(parts, 3.0)
    assert np.all(fo.clear_of_others(parts, 0.0))
    others = np.argwhere(~np.isin(fo.labels, [0] + [PART_NAMES.index(p) + 1 for p in parts]))
    kept = fo.xy[arm & fo.visible & clear]
    dropped = fo.xy[arm & fo.visible & ~clear]
    assert kept.shape[0] > 0 and dropped.shape[0] > 0
    d_kept = np.min(np.hypot(*(kept[:, None, ::-1] - others[None]).transpose(2, 0, 1)), axis=1)
    d_dropped = np.min(
        np.hypot(*(dropped[:, None, ::-1] - others[None]).transpose(2, 0, 1)), axis=1
    )
    assert np.all(d_kept >= 2.0) and np.all(d_dropped <= 3.5)


def test_refine_checks_its_arguments(planted):
    pose, prior, _, frames = planted
    n = len(frames)
    with pytest.raises(ValueError):
        refine_angles(frames, [_CENTRE] * n, _H, 1, prior[:-1], np.zeros((n, 2)), pose)
    with pytest.raises(ValueError):
        refine_angles(frames, [_CENTRE] * n, _H, 1, prior, np.zeros((n, 2)), pose, chains=["tail"])
    assert set(CHAINS) == {"trunk", "leg_near", "leg_far", "arm_near", "arm_far"}


@pytest.mark.parametrize("turn_sign", [1.0, -1.0])
def test_chain_grid_cost_matches_numpy_twin(turn_sign):
    from walker.hwta import _kernels as k

    rng = np.random.default_rng(5)
    h, w = 60, 50
    dist = rng.uniform(0, 6, (h, w)).astype(np.float32)
    phase = rng.uniform(0, np.pi, (h, w)).astype(np.float32)
    xy = rng.uniform(5, 45, (40, 2))
    orient = rng.uniform(0, np.pi, 40)
    seg = rng.integers(0, 3, 40).astype(np.int64)
    pivots = np.array([[25.0, 20.0], [27.0, 32.0], [26.0, 44.0]])
    signs = np.array([1.0, -1.0, 1.0])
    counts = np.array([5, 4, 3], dtype=np.int64)
    axes = np.zeros((3, 5))
    for j, c in enumerate(counts):
        axes[j, :c] = np.deg2rad(np.linspace(-8, 8, c))
    args = (xy, orient, seg, pivots, signs, turn_sign, axes, counts, dist, phase, 4.0, 0.5)
    np.testing.assert_allclose(k.chain_grid_cost(*args), k.chain_grid_cost_ref(*args), atol=1e-9)
