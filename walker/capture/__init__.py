"""The whole walker capture of Cheng & Moura (1999): ``walker capture VIDEO --out DIR``.

One call runs every stage on a side-view walking video and writes the
metarepresentation and its figures:

1. read the video (:func:`read_video`), downscaled to a working size of at
   most ``max_height`` rows (results are reported in the original video's
   pixels);
2. preprocessing (:mod:`walker.stabilize`, :mod:`walker.detect`,
   :mod:`walker.pursuit`): camera stabilisation, walker detection, pursuit of
   head and torso, on a lightly smoothed copy of the frames;
3. placement: torso centre from the pursuit, standing height from the
   detection boxes (:func:`walker.recognize.placement_from_boxes`, smoothed),
   rescaled after recognition by its model scale (:func:`scale_correction`);
4. posture recognition (:func:`walker.recognize.recognize_walk`): period,
   phase, recognised angles;
5. tracking (:func:`walker.hwta.track_walk`): refined anchors and tracked
   angles;
6. texture recovery (:mod:`walker.texture`) and the background mosaic;
7. outputs: ``meta.json``, ``textures/``, ``background.png``, ``angles.png``
   (Fig. 7), ``overlay.mp4`` and ``overlay_frames.png`` (Fig. 8) and
   ``resynth.mp4`` (video synthesised from the metarepresentation).

Recognition and tracking run over the *walker span*: the frames from the first
to the last detection. Frames inside the span without a detection are bridged
(the torso interpolated between registered frames, the height interpolated);
frames outside it get the pose continued at the recognised period, the
walking prior at that pose and the torso continued at constant velocity.
Both kinds are listed in ``meta.json`` (``walker_detected``,
``filled_frames``, ``walker_span``).

Conventions: points ``(x, y)`` pixels of the original video (x right, y
down, origin at the centre of the top-left pixel); angles in degrees in the
image plane (DESIGN.md, "Walker conventions"); poses in cycles, 0 at the near
heel strike. See ``docs/walker_capture.md``.

Modules: :mod:`walker.capture.video` (input, working size, checks),
:mod:`walker.capture.steps` (detection in reference coordinates, direction,
prior choice, placement, continuation over the clip),
:mod:`walker.capture.pipeline` (:func:`analyze_walk`: frames in, a
:class:`WalkCapture` out, no file written), :mod:`walker.capture.outputs`
(``meta.json`` and the other files), :mod:`walker.capture.progress` (stage
timing, progress bar or callback) and :mod:`walker.capture.command`
(:func:`capture` and ``walker capture``).
"""

from walker.capture.command import CaptureResult, add_cli_arguments, capture, run_cli
from walker.capture.outputs import BRIDGED_COLOUR, DETECTED_COLOUR, OUTPUT_FILES, SCHEMA
from walker.capture.pipeline import WalkCapture, analyze_walk, walker_passes
from walker.capture.progress import PROGRESS_REPORTS_PER_STAGE, STAGES, ProgressCallback
from walker.capture.steps import (
    AUTO_BANK_POSES,
    AUTO_FRAME_STEP,
    AUTO_MODEL,
    DEFAULT_MODEL,
    END_FIT_FRAMES,
    HEIGHT_WINDOW,
    MIN_SPAN_FRAMES,
    MIN_TRAVEL_HEIGHTS,
    PREPROCESS_BLUR,
    REGISTERED_STATUS,
    scale_correction,
)
from walker.capture.video import DEFAULT_MAX_HEIGHT, MIN_FRAME_SIDE, CaptureError, read_video

__all__ = [
    "SCHEMA",
    "STAGES",
    "ProgressCallback",
    "PROGRESS_REPORTS_PER_STAGE",
    "AUTO_MODEL",
    "DEFAULT_MODEL",
    "AUTO_FRAME_STEP",
    "AUTO_BANK_POSES",
    "PREPROCESS_BLUR",
    "HEIGHT_WINDOW",
    "MIN_TRAVEL_HEIGHTS",
    "MIN_SPAN_FRAMES",
    "REGISTERED_STATUS",
    "END_FIT_FRAMES",
    "DETECTED_COLOUR",
    "BRIDGED_COLOUR",
    "DEFAULT_MAX_HEIGHT",
    "MIN_FRAME_SIDE",
    "OUTPUT_FILES",
    "CaptureError",
    "CaptureResult",
    "WalkCapture",
    "read_video",
    "scale_correction",
    "analyze_walk",
    "walker_passes",
    "capture",
    "add_cli_arguments",
    "run_cli",
]
