"""The re-search of a low-confidence frame (``RecoveryParams.research_*``).

:meth:`fingermouse.tracker.FingerTracker.update` calls :func:`restart` on
a frame tracked below ``research_confidence``. :func:`research` looks for
the finger again near the track, scored by the tracker's own likelihood on
the frame:

1. the last confident frame's shape, centred on the track, at each hand
   scale of :data:`SCALES`, turned and shifted over a coarse grid, then
   finer around the grid's best few
   (:func:`fingermouse.likelihood.search_turned_shifted`); of the scales,
   a pose that passes ``research_accept`` first, then the highest score;
2. failing that, the tracked finger with its PIP and DIP bent otherwise
   (:func:`fingermouse.likelihood.search_bends`): a fast press or release
   that left the distal parts behind.

It returns the pose to restart at, or None, and keeps no state;
:func:`restart` restarts the tracker's engine there.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from fingermouse import likelihood as lk

if TYPE_CHECKING:  # (the tracker imports this module)
    from fingermouse.tracker import FingerState, FingerTracker


@dataclass(frozen=True)
class Found:
    """A pose the re-search accepted: part states (3, 6), their confidence
    (every part's score over its reference, the lowest), and the features
    it was scored on."""

    states: np.ndarray
    confidence: float
    features: lk.Features
    #: the hand's scale there over the track's (:data:`SCALES`)
    scale: float = 1.0


#: the hand scales (over the adapted one) the turned and shifted search
#: tries: a hand that comes nearer in a fast move is bigger when found
#: again (fast_blur at 15 fps: the proximal length 68 -> 77 px in two
#: frames), and the old shape put at the fingertip leaves the MCP off.
#: Each scale is scored with the shape prior expecting it. Measured
#: (session 16, fast_blur at 15 fps, tracker seeds 0-9): (1.0,) 0.827,
#: this 0.900; (0.87, 1, 1.15) 0.889, five scales 0.80-1.25 0.860
SCALES = (0.9, 1.0, 1.1)


def research(tracker: FingerTracker, frame: np.ndarray, state: FingerState) -> Found | None:
    """Search ``frame`` (H, W, 3) BGR again for the finger that ``tracker``
    tracked there as ``state`` with low confidence; the pose to restart at,
    or None when nothing found is both a finger like the learned one
    (``research_accept``, ``research_bend_accept``) and better than the track."""
    assert tracker.model is not None and tracker.image_shape is not None
    rec = tracker.params.recovery
    length = tracker.finger_length * tracker.hand_scale
    # the finger's shape of the last confident frame, centred on the track
    # (a lost track is often bent out of shape: moving it would not fit)
    good = np.array(tracker._good_states)
    joints = tracker.model.joint_points(list(tracker.states))
    centre = joints.mean(axis=0)
    shape = good.copy()
    shape[:, 4:6] += centre - tracker.model.joint_points(list(good)).mean(axis=0)
    reach = rec.research_range * length
    roi = lk.roi_around(joints, (reach + tracker.params.likelihood.roi_margin * length)
                        * max(SCALES), tracker.image_shape)  # fmt: skip
    feats = lk.compute_features(frame, roi, tracker.skin, tracker.colourless)
    n = max(int(round(rec.research_range / rec.research_step)), 1)
    best: tuple = ((False, -np.inf), None, 0.0, 1.0)
    for scale in SCALES:
        scorers = _scorers(tracker, feats, scale)
        moved, conf = lk.search_turned_shifted(
            scorers, scaled(shape, centre, scale), centre, tracker.ref_score,
            rec.research_step * length, n, rec.research_starts,
        )  # fmt: skip
        total = sum(float(f(moved[i : i + 1])[0]) for i, f in enumerate(scorers))
        # a pose that passes first, then the highest score (an unfit scale
        # can score higher on the hand's outline and fail on the finger)
        key = (conf >= rec.research_accept, total)
        if best[1] is None or key > best[0]:
            best = (key, moved, conf, scale)
    _, moved, conf, scale = best
    if conf >= rec.research_accept and conf > state.confidence:
        return Found(moved, min(conf, 1.0), feats, scale)
    moved, conf = lk.search_bends(
        _scorers(tracker, feats), np.array(tracker.states), tracker.ref_score
    )
    if conf < rec.research_bend_accept or conf <= state.confidence:
        return None
    return Found(moved, min(conf, 1.0), feats)


def restart(tracker: FingerTracker, frame: np.ndarray, state: FingerState) -> FingerState:
    """Search a low-confidence frame again (:func:`research`) and restart the
    track where it finds the finger, the key gate as it is (the finger was
    doubtful, not lost: a mid-press restart held it up). The hand scale is
    left to adapt as it does (set at once to a finger found at another
    scale: fast_blur at 15 fps, seeds 0-9, 0.900 -> 0.867)."""
    assert tracker.model is not None and tracker.engine is not None
    found = research(tracker, frame, state)
    if found is None:
        return state
    moved, confidence = list(found.states), found.confidence
    parts = tracker.model.parts
    tracker.engine.initialize(moved, [tracker._initial_spread(p.length) for p in parts])
    pending = tracker._pending
    assert pending is not None
    tracker._pending = (frame, pending[1], found.features, moved, confidence)
    return tracker._state(moved, state.t, confidence)


def scaled(states: np.ndarray, centre: np.ndarray, scale: float) -> np.ndarray:
    """Part states (n, 6) scaled by ``scale`` about ``centre`` (2,)."""
    out = np.array(states, dtype=float)
    out[:, 0:4] *= scale
    out[:, 4:6] = centre + scale * (out[:, 4:6] - centre)
    return out


def _scorers(tracker: FingerTracker, feats: lk.Features, scale: float = 1.0) -> list:
    """Per part ``score(states (K, 6)) -> (K,)``: the tracker's likelihood on
    ``feats``, its shape prior expecting the hand ``scale`` times as big."""
    assert tracker.model is not None
    expect = tracker._prior_scale() * scale

    def scorer(i: int, ref_length: float):
        look, prm, limits = tracker._look, tracker.params.likelihood, tracker._limits.part(i)
        return lambda x: lk.part_log_likelihood(
            x, look.points[i], look.app_ref[i], feats, look.g_half[i], ref_length, prm, limits
        )

    return [scorer(i, part.length * expect) for i, part in enumerate(tracker.model.parts)]
