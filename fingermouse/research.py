"""The re-search of a low-confidence frame (``RecoveryParams.research_*``).

:meth:`fingermouse.tracker.FingerTracker.update` calls :func:`research` on
a frame tracked below ``research_confidence``. It looks for the finger
again near the track, scored by the tracker's own likelihood on the frame:

1. the last confident frame's shape, centred on the track, turned and
   shifted over a coarse grid, then finer around the grid's best few
   (:func:`fingermouse.likelihood.search_turned_shifted`);
2. failing that, the tracked finger with its PIP and DIP bent otherwise
   (:func:`fingermouse.likelihood.search_bends`): a fast press or release
   that left the distal parts behind.

It returns the pose to restart at, or None. Nothing here keeps state.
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
    roi = lk.roi_around(joints, reach + tracker.params.likelihood.roi_margin * length,
                        tracker.image_shape)  # fmt: skip
    feats = lk.compute_features(frame, roi, tracker.skin, tracker.colourless)
    n = max(int(round(rec.research_range / rec.research_step)), 1)
    scorers = _scorers(tracker, feats)
    moved, conf = lk.search_turned_shifted(
        scorers, shape, centre, tracker.ref_score, rec.research_step * length, n,
        rec.research_starts,
    )  # fmt: skip
    if conf >= rec.research_accept and conf > state.confidence:
        return Found(moved, min(conf, 1.0), feats)
    moved, conf = lk.search_bends(scorers, np.array(tracker.states), tracker.ref_score)
    if conf < rec.research_bend_accept or conf <= state.confidence:
        return None
    return Found(moved, min(conf, 1.0), feats)


def _scorers(tracker: FingerTracker, feats: lk.Features) -> list:
    """Per part ``score(states (K, 6)) -> (K,)``: the tracker's likelihood on ``feats``."""
    callbacks = [tracker._likelihood_callback(i) for i in range(3)]
    return [lambda x, f=f: f(x, feats) for f in callbacks]
