"""Colourless footage (a greyscale or infrared camera, a grey video): the skin
model learns the finger's luminance instead of its chroma."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from fingermouse import likelihood as lk
from fingermouse import real_eval

CAM1 = real_eval.FOOTAGE / real_eval.CLIPS["cam1_test"]


def _grey(frame: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)


def test_grey_frames_are_colourless_and_a_small_coloured_patch_is_not():
    rng = np.random.default_rng(0)
    noisy = rng.integers(0, 256, (240, 320, 3), dtype=np.uint8)
    assert not lk.is_colourless(noisy)
    assert lk.is_colourless(_grey(noisy))
    assert lk.is_colourless(np.zeros((240, 320), np.uint8))
    grey = _grey(noisy)
    grey[100:110, 100:120] = (120, 150, 200)  # a skin-coloured patch on 0.26 % of the frame
    assert not lk.is_colourless(grey)


def test_a_grey_video_decodes_colourless(tmp_path):
    from fingermouse.video import VideoWriter

    rng = np.random.default_rng(1)
    frame = cv2.GaussianBlur(rng.integers(0, 256, (240, 320, 3), dtype=np.uint8), (9, 9), 3)
    writer = VideoWriter(tmp_path / "grey.mp4", 30.0)
    writer.write(_grey(frame))
    writer.write(frame)
    writer.close()
    cap = cv2.VideoCapture(str(tmp_path / "grey.mp4"))
    decoded = [cap.read()[1] for _ in range(2)]
    cap.release()
    assert lk.is_colourless(decoded[0]) and not lk.is_colourless(decoded[1])


def test_luminance_as_chroma_makes_the_skin_map_tell_a_bright_finger_from_its_background():
    frame = np.full((60, 80, 3), 60, np.uint8)
    frame[20:40, 30:50] = 170  # the finger, brighter than the desk
    for lum_as_chroma, separates in ((False, False), (True, True)):
        ycrcb = lk.to_ycrcb(frame, lum_as_chroma)
        skin = lk.SkinModel.fit(ycrcb[22:38, 32:48].reshape(-1, 3)[:, 1:3])
        maps = lk.features_from_ycrcb(ycrcb, (0, 0, 80, 60), skin).skin
        gap = float(maps[25:35, 35:45].mean() - maps[:, :20].mean())
        assert (gap > 0.9) is separates, (lum_as_chroma, gap)
    np.testing.assert_array_equal(lk.to_ycrcb(frame)[:, :, 0], lk.to_ycrcb(frame, True)[:, :, 1])


@pytest.mark.skipif(not CAM1.is_file(), reason=f"real footage not available ({CAM1})")
def test_a_grey_desk_clip_is_tracked_from_the_automatic_start(tmp_path, monkeypatch):
    """cam1_test in grey, first 150 frames, ``--init auto``: PIP and tip within
    0.35 L of MediaPipe's on >= 0.95 of frames 16-149 (0.925 with the chroma
    model, which is flat on grey frames; 0.985 with the luminance)."""
    from fingermouse.track import track_video
    from fingermouse.tracker import FingerTracker
    from fingermouse.video import VideoWriter

    video = tmp_path / "cam1_grey.mp4"
    cap, writer = cv2.VideoCapture(str(CAM1)), VideoWriter(video, 30.0)
    for _ in range(150):
        ok, frame = cap.read()
        assert ok
        writer.write(_grey(frame))
    cap.release()
    writer.close()
    seen = []
    learn = FingerTracker._learn

    def spy(self, *args, **kwargs):
        state = learn(self, *args, **kwargs)
        seen.append(self.colourless)
        return state

    monkeypatch.setattr(FingerTracker, "_learn", spy)
    states = list(track_video(video, None))
    assert seen and all(seen)
    ref = real_eval.load_reference("cam1_test")
    assert real_eval.score_desk([s for s in states if s.frame >= 16], ref).agree >= 0.95
