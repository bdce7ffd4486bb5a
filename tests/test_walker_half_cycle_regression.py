"""Regression (issue 17): half_cycle_cue crashed when no pixel agreed between the hypotheses.

On a real static-camera clip ``np.bincount`` got no agreeing pixels, returned
int64 counts-by-weight, and ``ref /= ...`` raised ``_UFuncOutputCastingError``.
"""

import numpy as np

from walker.recognize import half_cycle_cue


def test_no_agreeing_pixels_is_undecidable_not_a_crash():
    roi = np.full((6, 6, 3), 100, dtype=np.uint8)
    labels_a = np.zeros((6, 6), dtype=np.uint8)  # no labelled pixel: nothing agrees
    labels_b = np.zeros((6, 6), dtype=np.uint8)
    cue, n = half_cycle_cue(roi, labels_a, labels_b)
    assert (cue, n) == (0.0, 0)


def test_all_pixels_masked_out():
    roi = np.full((6, 6), 50, dtype=np.uint8)
    labels = np.full((6, 6), 2, dtype=np.uint8)
    cue, n = half_cycle_cue(roi, labels, labels, valid=np.zeros((6, 6), dtype=bool))
    assert (cue, n) == (0.0, 0)
