"""fingermouse.real_eval: scoring against the MediaPipe references (planted data),
the skip where the footage is absent, and the real clips (slow; skipped
where ../shared/data is absent)."""

import numpy as np
import pytest

from fingermouse import real_eval as re
from fingermouse.tracker import FingerState


def _state(frame: int, points, key: str = "up") -> FingerState:
    return FingerState(frame, frame / 30, np.asarray(points, float), 0.0, 0.0, key, 1.0)


def _hand(mcp, pip, tip, world=None) -> dict:
    image = np.zeros((21, 2))
    image[5], image[6], image[8] = mcp, pip, tip
    image[7] = 0.5 * (image[6] + image[8])
    return {"label": "Left", "score": 1.0, "image": image.tolist(), "world": world}


def test_pip_flexion():
    straight = [[0, 0, 0], [0, 10, 0], [0, 20, 0], [0, 30, 0], [0, 40, 0]]
    assert re.pip_flexion(straight) == pytest.approx(0.0)
    bent = [[0, 0, 0], [0, 10, 0], [0, 20, 0], [0, 20, 10], [0, 20, 20]]
    assert re.pip_flexion(bent) == pytest.approx(90.0)


def test_score_desk_counts_pip_and_tip_within_tolerance():
    # MediaPipe: proximal length 20 px; ours off by 0.2 L (ok), 0.5 L at the tip (miss), lost
    ref = {f: [_hand([0, 0], [20, 0], [50, 0])] for f in range(16, 20)}
    good = [[0, 0], [24, 0], [37, 0], [50, 0]]
    far_tip = [[0, 0], [20, 0], [35, 0], [60, 0]]
    states = [
        _state(15, good),  # outside the scored frames
        _state(16, good),
        _state(17, good),
        _state(18, far_tip),
        FingerState.not_found(19, 19 / 30),
    ]
    s = re.score_desk(states, ref)
    assert s.frames == 4
    assert s.agree == pytest.approx(0.5)
    assert s.found == pytest.approx(0.75)
    assert s.pip_median == pytest.approx(0.2)
    assert s.first_found == 15


def test_score_key_against_straight_and_curled_labels():
    straight = [[0, 0, 0], [0, 10, 0], [0, 20, 0], [0, 30, 0], [0, 40, 0]]
    curled = [[0, 0, 0], [0, 10, 0], [0, 20, 0], [0, 20, 10], [0, 20, 20]]
    c, s35 = 10 * np.cos(np.radians(35)), 10 * np.sin(np.radians(35))
    halfway = [[0, 0, 0], [0, 10, 0], [0, 20, 0], [0, 20 + c, s35], [0, 20 + 2 * c, 2 * s35]]
    ref = {
        0: [_hand([0, 0], [1, 0], [2, 0], straight)],
        1: [_hand([0, 0], [1, 0], [2, 0], curled)],
        2: [_hand([0, 0], [1, 0], [2, 0], curled)],
        3: [_hand([0, 0], [1, 0], [2, 0], halfway)],
    }
    pts = np.zeros((4, 2))
    states = [_state(0, pts, "up"), _state(1, pts, "down"), _state(2, pts, "up"), _state(3, pts)]
    s = re.score_key(states, ref)
    assert s.labelled == 3
    assert s.agree == pytest.approx(2 / 3)
    assert s.straight_agree == 1.0 and s.curled_agree == 0.5


def test_run_real_skips_without_footage(tmp_path):
    lines = []
    out = re.run_real(tmp_path, detector="model", log=lines.append)
    assert set(out) == set(re.CLIPS)
    assert all(v.startswith("skipped: footage not available") for v in out.values())
    assert len(lines) == len(re.CLIPS)


def test_reference_files_are_there():
    for name in re.CLIPS:
        ref = re.load_reference(name)
        assert len(ref) >= 200
        hands = [h for hs in ref.values() for h in hs]
        assert all(len(h["image"]) == 21 and len(h["world"]) == 5 for h in hands)


needs_data = pytest.mark.skipif(
    not re.FOOTAGE.is_dir(), reason=f"real footage not available ({re.FOOTAGE} is absent)"
)


@needs_data
def test_learned_detector_finds_the_desk_finger_where_mediapipe_does():
    """Detection alone, every 20th frame of 20-200 of both desk clips: the
    learned detector's PIP and tip within 0.35 L of MediaPipe's (full model)."""
    from fingermouse import hand_detector as hd
    from fingermouse.video import read_frames

    for name in ("cam0_test", "cam1_test"):
        ref = re.load_reference(name)
        hits = []
        for i, _, frame in read_frames(re.FOOTAGE / re.CLIPS[name]):
            if i > 200:
                break
            if i < 20 or i % 20:
                continue
            det = hd.find_finger(frame)
            lm = np.asarray(ref[i][0]["image"])
            length = np.linalg.norm(lm[6] - lm[5])
            ok = det is not None and all(
                np.linalg.norm(det.points[k] - lm[j]) <= re.TOLERANCE * length
                for k, j in ((1, 6), (3, 8))
            )
            hits.append(ok)
        assert np.mean(hits) >= 0.9, name


@needs_data
@pytest.mark.slow
@pytest.mark.timeout(900)  # (three real clips, 950 frames with detector calls)
def test_real_clips_from_the_automatic_start():
    """--init auto (learned detector first, model-based fallback; a
    disagreeing learned detection restarts the track at the doubt check):
    the issue's 0.9, measured over tracker seeds 0-2 as cam0 0.923-0.969,
    cam1 0.979 (docs/benchmarks.md); seed 0 here."""
    out = re.run_real(clips=["cam0_test", "cam1_test", "hand_landmarker_test_video"])
    assert out["cam0_test"].agree >= 0.9
    assert out["cam1_test"].agree >= 0.9
    assert out["hand_landmarker_test_video"]["key_down"] <= 0.05
