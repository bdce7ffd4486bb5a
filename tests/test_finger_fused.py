"""The fused annealing kernel: against its NumPy twin and against svmap's loop."""

import dataclasses

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fingermouse import _kernels as k
from fingermouse import likelihood as lk
from fingermouse import synth
from fingermouse.geometry import JOINT_NAMES
from fingermouse.tracker import FingerTracker, TrackerParams


@pytest.fixture(scope="module")
def clip():
    spec = synth.quick_scene("cluttered", n_frames=12)
    truth = synth.generate_truth(spec)
    return list(synth.render_frames(spec, truth)), truth


def _tracker(clip, fused: bool, frames: int = 6) -> FingerTracker:
    frames_, truth = clip
    tr = FingerTracker(TrackerParams.from_flat({"fused": fused, "seed": 3}))
    tr.initialize(frames_[0], {k_: truth[0][k_] for k_ in JOINT_NAMES}, truth[0]["flex_sign"])
    for f in frames_[1:frames]:
        tr.update(f)
    tr.settle()  # the last frame's bookkeeping done, so that its results can be copied
    return tr


def test_fused_frame_equals_svmap_loop(clip):
    """From the same state and the same random stream, one frame through the
    fused kernel gives what svmap's generic annealing loop gives."""
    frames, _ = clip
    fused, plain = _tracker(clip, True), _tracker(clip, False)
    # bring both to the same state (they agree to rounding anyway)
    for a, b in zip(fused.engine.beliefs, plain.engine.beliefs, strict=True):
        b.particles, b.log_weights = a.particles.copy(), a.log_weights.copy()
        b.estimate, b.previous_estimate = a.estimate.copy(), a.previous_estimate.copy()
    plain.hand_scale, plain.skin = fused.hand_scale, dataclasses.replace(fused.skin)
    plain.rng.bit_generator.state = fused.rng.bit_generator.state
    plain.prev_gray = fused.prev_gray
    got, want = fused.update(frames[6]), plain.update(frames[6])
    assert_allclose(got.points, want.points, atol=1e-7)
    assert len(fused.engine.trace) == len(plain.engine.trace) == 1 + 6 + 5 * 3
    for tf, tp in zip(fused.engine.trace, plain.engine.trace, strict=True):
        assert_allclose(np.array(tf), np.array(tp), atol=1e-6)
    for a, b in zip(fused.engine.beliefs, plain.engine.beliefs, strict=True):
        assert_allclose(a.particles, b.particles, atol=1e-6)
        assert_allclose(a.log_weights, b.log_weights, atol=1e-6)


@pytest.fixture
def problem_args(clip, monkeypatch):
    """The arguments of the fused kernel's call for one frame."""
    frames, _ = clip
    tr = _tracker(clip, True)
    seen = {}
    real = lk.anneal_parts

    def spy(*args, **kw):
        seen["args"] = args
        return real(*args, **kw)

    monkeypatch.setattr(lk, "anneal_parts", spy)
    tr.update(frames[6])
    return seen["args"]


@pytest.mark.parametrize("with_particles", [True, False])
def test_fused_kernel_matches_its_numpy_twin(problem_args, with_particles):
    """Steps 2 and 3 from the particles (the tracker's call), and step 3 alone
    from a given start."""
    problem, *rest = problem_args
    assert problem.particles is not None and problem.unconstrained_iterations == 3
    if not with_particles:
        start = problem.particles[:, 0] + 0.5
        problem = dataclasses.replace(problem, particles=None, mu=start)
    got = lk.anneal_parts(problem, *rest)
    want = lk.anneal_parts(problem, *rest, kernel=k.anneal_parts_ref)
    assert got.updated.all() and want.updated.all()
    for field in ("mu", "trace", "samples", "log_w", "log_likelihood"):
        assert_allclose(getattr(got, field), getattr(want, field), atol=1e-6, err_msg=field)
    if with_particles:
        assert_allclose(got.particle_log_w, want.particle_log_w, atol=1e-9)
        # the start is one particle per part
        for i in range(3):
            assert np.any(np.all(problem.particles[i] == got.trace[0, i], axis=1))
    else:
        assert got.particle_log_w is None and want.particle_log_w is None
        assert_allclose(got.trace[0], start)


def test_fused_kernel_keeps_a_node_without_support(problem_args):
    """Samples that are all impossible (weight 0) leave that node where it was."""
    problem, *rest = problem_args
    mu = problem.mu.copy()
    mu[1, :4] = [1.0, 0.0, 0.0, -1.0]  # a reflection: the likelihood is -inf around it
    bad = dataclasses.replace(problem, mu=mu, t_factor=problem.t_factor * 1e-6, particles=None)
    for kernel in (k.anneal_parts, k.anneal_parts_ref):
        out = lk.anneal_parts(bad, *rest, kernel=kernel)
        assert not out.updated[1] and out.updated[0] and out.updated[2]
        assert_allclose(out.mu[1], mu[1])


def test_fused_kernel_with_the_dip_band_matches_its_numpy_twin(problem_args):
    """The DIP-PIP coupling (``dip_band``) in the annealing sweeps: the kernel
    and its twin agree, and a tight band moves the result (it is not ignored)."""
    problem, *rest = problem_args
    lp = dataclasses.replace(
        TrackerParams().likelihood, dip_band_sigma_deg=1.0, dip_band_margin_deg=0.0,
        dip_band_first=0, dip_coupling_ratios=(0.9, 0.9),
    )  # fmt: skip
    band = lk.dip_band_prm(lp, 1)
    got = lk.anneal_parts(problem, *rest, dip_band=band)
    want = lk.anneal_parts(problem, *rest, kernel=k.anneal_parts_ref, dip_band=band)
    for field in ("mu", "trace", "samples", "log_w", "log_likelihood"):
        assert_allclose(getattr(got, field), getattr(want, field), atol=1e-6, err_msg=field)
    off = lk.anneal_parts(problem, *rest)
    assert np.abs(off.mu - got.mu).max() > 1e-3
    assert_allclose(lk.dip_band_prm(TrackerParams().likelihood, 1), np.zeros(6))
