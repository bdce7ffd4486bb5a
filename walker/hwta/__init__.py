"""Tracking stage of the Cheng & Moura (1999) walker capture: the HWTA.

The Human Walking Tracking Algorithm (paper Fig. 5) refines the recognised
posture (:mod:`walker.recognize`: the walking prior at a pose that is linear
in the frame number) into tracked joint angles:

1. **Anchor frames** (:func:`locate_anchors`). Anchors (pose 0, near heel
   strike) and complement anchors (pose 0.5) are found one after the other.
   The next anchor is predicted from the previous cycle durations with the
   AR(1) model of paper Eq. 2 and searched for in a window of a few frames
   around the prediction; complement anchors are searched for around the
   middle of each cycle. The search minimises an SSD (Eq. 10) between each
   frame's walker region and the model walker rendered at poses near the
   anchor pose -- here a phase-filtered truncated *squared chamfer* distance
   between edge images (:func:`walker.hwta._kernels.chamfer_ssd`), summed along
   the frames of the window for a sub-frame anchor time.
2. **Registration** (:func:`canonical_gray`). Each frame's walker region is
   resampled to a canonical scale around the torso centre of the pursuit (or
   any placement), so that the model walker is fixed up to a small torso
   offset that the tracker estimates.
3. **Limb tracking** (:func:`track_limbs`). Each limb is a planar
   manipulator (legs: thigh, shank, foot from the hip; arms: upper arm,
   forearm from the shoulder), the trunk rotates about the torso centre and
   the head about the neck. Between consecutive frames the increments of the
   14 degrees of freedom are solved for by Gauss-Newton on the brightness
   constancy (optical-flow) constraint ``I_t(W(x; q_t)) = I_{t-1}(x)`` over
   the pixels of each part (part masks from
   :func:`walker.render.render_part_masks` at the current estimate), where
   the image motion of a pixel is the manipulator Jacobian
   (:func:`manipulator_jacobian`) times the increments: a Lucas-Kanade
   iteration with warping (coarse to fine over blur levels if asked). Kinematic
   constraints are joint limits (:func:`joint_limits`); dynamic constraints
   are an AR(1) prior on the departures from the walking prior at the
   refined pose (smooth in time, pulled to the prior). The frame-to-frame
   estimates are increments (odometry), and they are fused with that prior
   by an information filter that treats them as such. Passes run forward from
   each anchor and backward from the next, reset at the anchors to the prior
   at the refined pose, and are blended by their information where they
   meet.

Conventions: images ``[row, col]``; points ``(x, y)`` pixels, origin at the
centre of the top-left pixel; angles in degrees with the signs of
:mod:`walker.body` (DESIGN.md, "Walker conventions"); poses in cycles, 0 at
the near heel strike. See ``docs/walker_tracking.md``.

Modules: :mod:`walker.hwta.kinematics` (state, part frames, Jacobian, joint
limits), :mod:`walker.hwta.anchors` (step 1), :mod:`walker.hwta.registration`
(step 2), :mod:`walker.hwta.limbs` (step 3) and :mod:`walker.hwta.stage`
(:func:`track_walk`, the three in order). Every public name is importable
from :mod:`walker.hwta` itself.
"""

from walker.hwta.anchors import (
    Anchors,
    AnchorSettings,
    fuse_events,
    locate_anchors,
    pose_from_events,
)
from walker.hwta.kinematics import (
    CHAIN_SIGNS,
    N_STATE,
    PIVOT_JOINTS,
    joint_limits,
    manipulator_jacobian,
    part_frames,
    warp_part_points,
)
from walker.hwta.limbs import (
    LimbStep,
    TrackingResult,
    TrackSettings,
    limb_step,
    track_limbs,
)
from walker.hwta.registration import canonical_gray
from walker.hwta.stage import periodic_departure, placement_correction, track_walk

__all__ = [
    "N_STATE",
    "PIVOT_JOINTS",
    "CHAIN_SIGNS",
    "part_frames",
    "warp_part_points",
    "manipulator_jacobian",
    "joint_limits",
    "AnchorSettings",
    "Anchors",
    "fuse_events",
    "locate_anchors",
    "pose_from_events",
    "canonical_gray",
    "TrackSettings",
    "LimbStep",
    "limb_step",
    "TrackingResult",
    "track_limbs",
    "placement_correction",
    "periodic_departure",
    "track_walk",
]
