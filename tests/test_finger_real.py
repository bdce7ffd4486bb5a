"""The finger tracker on real footage from ../shared/data (skipped where absent).

No pixel ground truth exists for these clips; what is checked is what the
footage can tell: the tracker stays on the finger (confidence) through a real
desk scene, and its key state matches straight/curled labels derived from the
MediaPipe 3-D keypoints shipped with the ASL clip.
"""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

TOOL = Path(__file__).resolve().parents[1] / "tools" / "real_footage.py"
spec = importlib.util.spec_from_file_location("real_footage", TOOL)
real = importlib.util.module_from_spec(spec)
spec.loader.exec_module(real)

needs_data = pytest.mark.skipif(
    not real.DATA.is_dir(), reason=f"real footage not available ({real.DATA} is absent)"
)


@needs_data
def test_cam1_desk_clip_stays_on_the_finger():
    states = real.track_clip(
        real.DATA / "handpose3d_stereo" / "cam1_test.mp4", 20, 120, real.CAM1_INIT, None
    )
    conf = np.array([s.confidence for _, s in states])
    tips = np.array([s.points[3] for _, s in states])
    assert len(states) == 101
    assert np.mean(conf >= 0.5) >= 0.95
    # the hand really moves across the desk in these frames, and so does the tip
    assert np.ptp(tips[:, 0]) > 60


@needs_data
def test_asl_clip_key_state_matches_straight_and_curled_labels():
    asl = real.DATA / "tfjs_asl_hand"
    import json

    k = np.asarray(json.loads((asl / "asl_hand.full.json").read_text())[135], float)
    init = {
        n: list(k[j, :2]) for n, j in zip(("mcp", "pip", "dip", "tip"), (5, 6, 7, 8), strict=True)
    }
    from dataclasses import replace

    from fingermouse.tracker import TrackerParams

    # the tracked pose's key (the key gate off) against MediaPipe's labels
    p = TrackerParams()
    pose_only = replace(p, recovery=replace(p.recovery, key_gate=False))
    states = real.track_clip(asl / "asl_hand.25fps.mp4", 135, 200, init, None, pose_only)
    pip = real.mediapipe_angles(asl / "asl_hand_3d.full.json")[[i for i, _ in states], 1]
    ours = np.array([s.key == "down" for _, s in states])
    labelled = (pip < 25) | (pip > 45)
    assert labelled.sum() > 40
    assert np.mean(ours[labelled] == (pip[labelled] > 45)) >= 0.9
    # as reported (the gate on): it only ever holds the key up, so the
    # straight frames agree as well; after the loss of confidence in the fist
    # (frames below 0.3) the curled frames are held up until the finger has
    # been seen straight again (0.34 of them agree; issue 14's 0.9 is open)
    gated = real.track_clip(asl / "asl_hand.25fps.mp4", 135, 200, init, None)
    down = np.array([s.key == "down" for _, s in gated])
    straight = pip < 25
    assert np.mean(~down[straight]) >= np.mean(~ours[straight]) >= 0.9
    assert not np.any(down & ~ours)
