"""Capture a walker: joint angles, gait period and phase from a side view.

Renders a short walking clip with ground truth (``walker.synth``), runs the
whole Cheng–Moura capture on it (stabilisation, detection, posture
recognition, articulated tracking; texture recovery and re-synthesis are
switched off here to keep it quick) and compares the period with the truth.

    python docs/examples/walker_capture.py
"""

import dataclasses
import tempfile

from walker import synth
from walker.body import ANGLE_NAMES
from walker.capture import capture

spec = dataclasses.replace(synth.STANDARD_WALKER_SCENES["static_cam"], n_frames=100)
with tempfile.TemporaryDirectory() as tmp:
    video = synth.write_scene(spec, tmp)
    result = capture(video, f"{tmp}/capture", resynth=False, overlay=False, progress=False)
    print(f"walking period {result.period_frames:.1f} frames (truth {spec.period_frames:.1f})")
    print(f"direction {result.direction:+d}, pose at frame 0 {result.phase:.2f}", end=" ")
    print(f"(truth {spec.phase})")
    knee = result.angles[:5, ANGLE_NAMES.index("knee_near")]
    print(f"near knee over the first 5 frames (deg): {knee.round(1).tolist()}")
    print(f"wrote {sorted(result.files)} to the capture folder")
