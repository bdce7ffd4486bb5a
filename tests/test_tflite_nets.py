"""fingermouse.tflite_nets: the hand models under LiteRT and OpenCV's DNN give the same outputs."""

from __future__ import annotations

import numpy as np
import pytest

from fingermouse import hand_detector as hd
from fingermouse import synth
from fingermouse import tflite_nets as tn

HAS_LITERT = tn._litert_interpreter() is not None


def test_the_backend_is_chosen_by_name_or_environment(monkeypatch):
    monkeypatch.setenv(tn.BACKEND_ENV, "opencv")
    assert tn.chosen_backend() == "opencv"
    assert tn.TFLiteNet(hd.PALM_MODEL).backend == "opencv"
    monkeypatch.setenv(tn.BACKEND_ENV, "onnx")
    with pytest.raises(RuntimeError, match="expected one of auto, litert, opencv"):
        tn.chosen_backend()
    monkeypatch.delenv(tn.BACKEND_ENV)
    assert tn.chosen_backend() == ("litert" if HAS_LITERT else "opencv")
    monkeypatch.setattr(tn, "_litert_interpreter", lambda: None)
    assert tn.chosen_backend("auto") == "opencv"
    with pytest.raises(RuntimeError, match="ai-edge-litert is not installed"):
        tn.chosen_backend("litert")
    with pytest.raises(RuntimeError, match="model file missing"):
        tn.TFLiteNet(hd.MODEL_DIR / "absent.tflite")


def _hand_image(size: int) -> np.ndarray:
    """A rendered hand, warped as the detector warps it (RGB float32 in [0, 1])."""
    spec = synth.quick_scene("plain", n_frames=1)
    frame = next(iter(synth.render_frames(spec)))
    h, w = frame.shape[:2]
    side = float(max(h, w))
    import cv2

    corners = cv2.boxPoints(((w / 2, h / 2), (side, side), 0.0)).astype(np.float64)
    return hd._warp(frame, corners, size, cv2.BORDER_CONSTANT)


@pytest.mark.skipif(not HAS_LITERT, reason="ai-edge-litert is not installed here")
@pytest.mark.parametrize("model, size", [(hd.PALM_MODEL, 192), (hd.LANDMARK_MODEL, 224)])
def test_litert_and_opencv_give_the_same_outputs(model, size):
    litert, opencv = tn.TFLiteNet(model, "litert"), tn.TFLiteNet(model, "opencv")
    rng = np.random.default_rng(3)
    for image in (_hand_image(size), rng.random((size, size, 3)).astype(np.float32)):
        a, b = litert.run(image), opencv.run(image)
        assert list(a) == list(b)
        for name in a:
            assert a[name].shape == b[name].shape, name
            scale = max(1.0, float(np.abs(b[name]).max()))
            np.testing.assert_allclose(a[name], b[name], rtol=0, atol=1e-3 * scale, err_msg=name)
