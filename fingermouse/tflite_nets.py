"""The learned hand detector's two TFLite models, run by LiteRT or OpenCV.

LiteRT (Google's TFLite runtime, the ``ai-edge-litert`` package, with its
XNNPACK CPU kernels, one thread) runs MediaPipe's palm and landmark models
4.5 and 2.9 times faster than OpenCV's DNN module (13 against 61 ms and 6.5
against 19 ms of CPU on this project's machine; docs/hand_detector.md), and
gives the same outputs to 1e-4. The finder's call, most of which these
models are, decides how soon a real-time worker finds the finger and how
much CPU a doubt check takes from the frames. So LiteRT is used where it is
installed (a dependency on Linux x86-64), and OpenCV's DNN (>= 5.1 reads
both models) everywhere else. ``FINGERMOUSE_TFLITE=opencv`` (or ``litert``)
chooses one.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np

#: the environment variable that chooses the runtime: auto, litert or opencv
BACKEND_ENV = "FINGERMOUSE_TFLITE"
BACKENDS = ("auto", "litert", "opencv")


def _litert_interpreter() -> Any:
    """LiteRT's Interpreter class, or None where the package is not installed."""
    try:
        from ai_edge_litert.interpreter import Interpreter
    except ImportError:
        return None
    return Interpreter


def chosen_backend(backend: str | None = None) -> str:
    """``litert`` or ``opencv``: ``backend`` (default: $FINGERMOUSE_TFLITE, else
    auto); auto is LiteRT where it is installed. Unknown names and an
    unavailable LiteRT asked for by name raise RuntimeError."""
    name = (backend or os.environ.get(BACKEND_ENV) or "auto").strip().lower()
    if name not in BACKENDS:
        raise RuntimeError(f"{BACKEND_ENV}={name!r}: expected one of {', '.join(BACKENDS)}")
    has_litert = _litert_interpreter() is not None
    if name == "litert" and not has_litert:
        raise RuntimeError(f"{BACKEND_ENV}=litert, but ai-edge-litert is not installed")
    if name == "auto":
        return "litert" if has_litert else "opencv"
    return name


@contextlib.contextmanager
def _quiet_stderr() -> Iterator[None]:
    """The process's standard error (file descriptor 2) sent to /dev/null for
    a moment: LiteRT's runtime prints "INFO: Created TensorFlow Lite XNNPACK
    delegate for CPU." there when a model is loaded, and no setting stops it."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no descriptor 2 (a daemon, a test capture)
        yield
        return
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


class TFLiteNet:
    """One TFLite model with one float32 RGB input; :meth:`run` gives its
    outputs by name (the model's own: ``Identity``, ``Identity_1``, ...,
    the same under both runtimes). Calls are serialised (neither runtime's
    model may run on two threads at once)."""

    def __init__(self, path: Path, backend: str | None = None) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise RuntimeError(f"model file missing: {self.path} (a broken installation)")
        self.backend = chosen_backend(backend)
        self._lock = threading.Lock()
        if self.backend == "litert":
            with _quiet_stderr():
                interpreter = _litert_interpreter()(model_path=str(self.path), num_threads=1)
                interpreter.allocate_tensors()
            self._interpreter = interpreter
            self._input = interpreter.get_input_details()[0]["index"]
            self._outputs = [(o["name"], o["index"]) for o in interpreter.get_output_details()]
        else:
            if not hasattr(cv2.dnn, "readNetFromTFLite"):
                raise RuntimeError(
                    f"OpenCV {cv2.__version__} has no cv2.dnn.readNetFromTFLite (needs >= 4.8)"
                )
            self._net = cv2.dnn.readNetFromTFLite(str(self.path))
            self._names = list(self._net.getUnconnectedOutLayersNames())

    def run(self, rgb: np.ndarray) -> dict[str, np.ndarray]:
        """The outputs for one (S, S, 3) float32 RGB image in [0, 1]."""
        with self._lock:
            if self.backend == "litert":
                self._interpreter.set_tensor(self._input, np.ascontiguousarray(rgb[None]))
                self._interpreter.invoke()
                return {name: self._interpreter.get_tensor(i) for name, i in self._outputs}
            self._net.setInput(np.ascontiguousarray(rgb.transpose(2, 0, 1)[None]))
            return dict(zip(self._names, self._net.forward(self._names), strict=True))
