"""Posture recognition of the Cheng & Moura (1999) walker capture.

For every frame the walker's edges are matched against edge images of the
synthesized model walker rendered at a set of candidate poses ``p`` in
``[0, 1)`` (one gait cycle of the walking prior, :mod:`walker.gait`):

1. The walker's region of interest (ROI) is resampled to a *canonical* scale
   (body height ``H0`` pixels, torso centre at a fixed ROI point) from the
   torso centre and body height of the pursuit stage; colour Canny edges and
   their gradient orientation are taken there (:func:`data_features`).
2. For each candidate pose the model's edge image, its distance map (paper
   Eq. 5: distance to the nearest model edge) and phase map (Eq. 6: edge
   orientation at the nearest model edge) are precomputed once per body
   shape and walking direction (:class:`ModelBank`).
3. The similarity (Eq. 8) is a symmetric, phase filtered, truncated chamfer
   score: data edges count only where their orientation agrees with the
   model's phase map (modulo pi), and model edges only where theirs agrees
   with the data's phase map (:func:`edge_similarity` is one direction).
   Each pose is aligned by a small local search over translation and scale
   (:func:`walker._kernels.align_poses`); the best pose of a frame is the
   argmax over poses (Eq. 7).
4. Pose is linear in frame number, ``p_n = (n - n0) / T mod 1`` (Eq. 9);
   :func:`fit_pose_line` fits it robustly with the wrap at 1 handled by a
   circular periodogram and inlier least squares.

Half-cycle ambiguity: in a side view the near and far limbs are alike, so
poses ``p`` and ``p + 0.5`` have (nearly) the same edges -- the silhouettes
are identical and only which limb occludes which differs. Edges decide the
pose modulo 0.5 well; the half cycle is decided by a depth cue
(:func:`half_cycle_cue`): where the two hypotheses disagree about which
limb is visible (a leg crossing the other, an arm over the torso), the data
should look like the part that hypothesis puts in front. See
``docs/walker_recognition.md``.

Conventions: images ``[row, col]``; points ``(x, y)`` pixels with the origin
at the centre of the top-left pixel; sizes ``(width, height)`` as in
:mod:`walker.render`; poses in cycles, ``p = 0`` near heel strike.

Modules: :mod:`walker.recognize.geometry` (canonical ROI, settings, placement
from boxes), :mod:`walker.recognize.features` (edge, distance and phase maps
of a frame; steps 1-2), :mod:`walker.recognize.templates` (the model bank;
step 2), :mod:`walker.recognize.matching` (similarity, depth cue, per-frame
recognition; step 3), :mod:`walker.recognize.linefit` (step 4) and
:mod:`walker.recognize.stage` (:func:`recognize_walk`, all of them in
order). Every public name is importable from :mod:`walker.recognize` itself.
"""

from walker.recognize.features import (
    DataFeatures,
    data_features,
    distance_phase_maps,
    edge_features,
    edge_orientation,
    extract_roi,
)
from walker.recognize.geometry import (
    BOX_HEIGHT_RATIO,
    ROI_BOTTOM,
    ROI_HALF_WIDTH,
    ROI_TOP,
    TOP_TO_TORSO,
    CanonicalFrame,
    MatchSettings,
    placement_from_boxes,
)
from walker.recognize.linefit import LineFit, fit_pose_line, recognition_angles, resolve_half_cycle
from walker.recognize.matching import (
    RecognitionResult,
    edge_similarity,
    half_cycle_cue,
    match_features,
    pose_similarity,
    recognize_poses,
)
from walker.recognize.stage import WalkRecognition, recognize_walk
from walker.recognize.templates import ModelBank, model_bank

__all__ = [
    "ROI_HALF_WIDTH",
    "ROI_TOP",
    "ROI_BOTTOM",
    "BOX_HEIGHT_RATIO",
    "TOP_TO_TORSO",
    "CanonicalFrame",
    "MatchSettings",
    "ModelBank",
    "model_bank",
    "DataFeatures",
    "extract_roi",
    "data_features",
    "edge_orientation",
    "distance_phase_maps",
    "edge_similarity",
    "pose_similarity",
    "edge_features",
    "match_features",
    "half_cycle_cue",
    "placement_from_boxes",
    "RecognitionResult",
    "recognize_poses",
    "LineFit",
    "fit_pose_line",
    "resolve_half_cycle",
    "recognition_angles",
    "WalkRecognition",
    "recognize_walk",
]
