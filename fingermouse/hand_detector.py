"""A learned hand detector: MediaPipe's palm and hand-landmark models in OpenCV's DNN.

The two networks are MediaPipe's ``palm_detection_lite.tflite`` and
``hand_landmark_lite.tflite`` (Apache-2.0, shipped unchanged in
``fingermouse/models/`` with their LICENSE and a NOTICE; nothing is
downloaded). LiteRT (``ai-edge-litert``) runs them where it is installed,
OpenCV's DNN (>= 5.1, ``cv2.dnn.readNetFromTFLite``) elsewhere
(:mod:`fingermouse.tflite_nets`); the pre- and post-processing of
MediaPipe's hand graph is re-implemented here:

1. **Palm detection** on the whole frame, letterboxed into 192 x 192 (RGB in
   [0, 1], zero border): 2016 SSD anchors (strides 8, 16, 16, 16, two anchors
   per cell, fixed size), box and 7 keypoints decoded relative to them, scores
   by a sigmoid, weighted non-maximum suppression (IoU 0.3).
2. **Hand rectangle** from each palm: rotated so that the wrist -> middle-MCP
   keypoints point up, shifted by half its height toward the fingers, made
   square on its long side and scaled 2.6 times.
3. **Hand landmarks** on that rectangle warped to 224 x 224: 21 points (and a
   hand-presence score), projected back into the frame.
4. **The index finger** (landmarks 5 MCP, 6 PIP, 7 DIP, 8 TIP) becomes a
   :class:`HandDetection` in the tracker's INIT form, with the flexion side
   from where the other fingers lie and a score that says how much it looks
   like a pointing finger (see :func:`finger_from_landmarks`).

``tests/test_hand_detector.py`` checks steps 1-3 against MediaPipe's own
graph on real crops (``tools/reference/hand_crops.jsonl``), under both
runtimes. On one core a frame costs about 13 ms (palm) plus 6.5 ms per hand
(landmarks) with LiteRT, 50-60 and 17-19 ms with OpenCV's DNN.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from fingermouse.geometry import JOINT_NAMES
from fingermouse.tflite_nets import TFLiteNet

MODEL_DIR = Path(__file__).resolve().parent / "models"
PALM_MODEL = MODEL_DIR / "palm_detection_lite.tflite"
LANDMARK_MODEL = MODEL_DIR / "hand_landmark_lite.tflite"

PALM_SIZE = 192
LANDMARK_SIZE = 224
#: SSD anchor options of MediaPipe's palm detection (palm_detection_cpu graph)
ANCHOR_STRIDES = (8, 16, 16, 16)
#: palms scoring below this are dropped (MediaPipe's min_detection_confidence)
PALM_MIN_SCORE = 0.5
NMS_IOU = 0.3
#: the hand rectangle from a palm (MediaPipe's RectTransformationCalculator)
RECT_SCALE = 2.6
RECT_SHIFT_Y = -0.5
#: where the palm's usual crop gives no pointing index scoring WIDE_BELOW,
#: the landmarks are looked for again on that crop widened to this scale
#: (then on the crop made from those landmarks). Our rendered hands' palms are
#: small beside the finger: the palm box is 0.6-0.7 of the index's MCP -> tip
#: length, so the 2.6x crop cuts the finger off and the landmarks are wrong
#: (the index right on 1 of 300 frames of the skin_surfaces tuning seeds,
#: frames 0-44, every 3rd, though a palm is found on 202); on crops placed
#: from the true finger (centred at its MCP, 2.2-3 of its length) they are
#: right on 75 of 75 key-up frames. Measured single-frame (find_finger,
#: confident, those frames): skin_surfaces right 0 -> 21, wrong 1 -> 1;
#: desk (same frames) right 2 -> 21, wrong 0 -> 0
WIDE_RECT_SCALE = 4.5
WIDE_BELOW = 0.6
#: MediaPipe's TensorsToLandmarksCalculator divides z by this (normalize_z)
LANDMARK_Z_SCALE = 0.4
#: a hand whose landmark model's presence score is below this is dropped
MIN_PRESENCE = 0.5
#: index landmarks: MCP, PIP, DIP, TIP
INDEX = (5, 6, 7, 8)
#: the curled fingers' landmarks (middle, ring, little: PIP, DIP, TIP)
CURLED = (10, 11, 12, 14, 15, 16, 18, 19, 20)


@dataclass(frozen=True)
class Palm:
    """A palm found by the palm detector, in pixels of the frame.

    Attributes
    ----------
    score : float
    box : (4,) ndarray of float
        ``xmin, ymin, width, height``.
    keypoints : (7, 2) ndarray of float
        ``(x, y)``: wrist centre, index MCP, middle MCP, ring MCP, little MCP,
        thumb CMC, thumb MCP (MediaPipe's order).
    """

    score: float
    box: np.ndarray
    keypoints: np.ndarray


@dataclass(frozen=True)
class HandRect:
    """A rotated square around a hand: centre ``(x, y)`` and side in pixels,
    rotation in radians (MediaPipe's convention: the wrist -> fingers
    direction is turned to point up)."""

    x: float
    y: float
    width: float
    height: float
    rotation: float

    def corners(self) -> np.ndarray:
        """(4, 2) corners as ``cv2.boxPoints`` orders them."""
        return cv2.boxPoints(
            ((self.x, self.y), (self.width, self.height), float(np.degrees(self.rotation)))
        ).astype(np.float64)


@dataclass(frozen=True)
class Hand:
    """One hand: its 21 landmarks and where they came from.

    Attributes
    ----------
    landmarks : (21, 3) ndarray of float
        ``x, y`` pixels of the frame and ``z`` (depth relative to the wrist, in
        the same scale as ``x``; smaller is nearer the camera).
    presence : float
        The landmark model's hand-presence score in [0, 1].
    handedness : float
        The landmark model's handedness output (MediaPipe's graph labels a
        hand ``Left`` above 0.5, assuming a mirrored, selfie image).
    palm : Palm
    rect : HandRect
    """

    landmarks: np.ndarray
    presence: float
    handedness: float
    palm: Palm
    rect: HandRect


@dataclass(frozen=True, eq=False)
class HandDetection:
    """An index finger found by the learned detector (the tracker's detection form).

    Attributes
    ----------
    points : (4, 2) ndarray of float
        ``mcp``, ``pip``, ``dip``, ``tip``, ``(x, y)`` pixels of the frame.
    flex_sign : {+1, -1}
        +1 when flexion turns the finger clockwise on screen (y down).
    score : float
        In [0, 1]: hand presence times how much the index looks like a
        pointing finger; 0.6 and more is confident.
    width : float
        Estimated finger width, pixels (a fraction of the proximal length).
    cues : dict of str to float
    hand : Hand
        The landmarks it came from.
    """

    points: np.ndarray
    flex_sign: int
    score: float
    width: float = 0.0
    cues: dict[str, float] = field(default_factory=dict)
    hand: Hand | None = None

    @property
    def length(self) -> float:
        """mcp -> pip -> dip -> tip, pixels."""
        return float(np.sum(np.linalg.norm(np.diff(self.points, axis=0), axis=1)))

    def to_init(self) -> dict[str, Any]:
        """``{"mcp": [x, y], "pip": ..., "dip": ..., "tip": ..., "flex_sign": 1 | -1}``."""
        out: dict[str, Any] = {
            n: [round(float(p[0]), 3), round(float(p[1]), 3)]
            for n, p in zip(JOINT_NAMES, self.points, strict=True)
        }
        out["flex_sign"] = int(self.flex_sign)
        return out


# ---------------------------------------------------------------------------
# palm detection
# ---------------------------------------------------------------------------


@functools.cache
def palm_anchors() -> np.ndarray:
    """The 2016 anchor centres of the palm model, ``(x, y)`` in [0, 1].

    MediaPipe's SsdAnchorsCalculator with 4 layers, strides 8, 16, 16, 16,
    aspect ratio 1 plus the interpolated scale (two anchors per cell and
    layer), offsets 0.5 and fixed anchor size (width = height = 1); layers of
    equal stride share their cells, anchors of a cell are consecutive.
    """
    out = []
    i = 0
    while i < len(ANCHOR_STRIDES):
        j = i
        while j < len(ANCHOR_STRIDES) and ANCHOR_STRIDES[j] == ANCHOR_STRIDES[i]:
            j += 1
        n_per_cell = 2 * (j - i)
        cells = int(np.ceil(PALM_SIZE / ANCHOR_STRIDES[i]))
        c = (np.arange(cells) + 0.5) / cells
        yy, xx = np.meshgrid(c, c, indexing="ij")
        grid = np.stack([xx.ravel(), yy.ravel()], 1)
        out.append(np.repeat(grid, n_per_cell, axis=0))
        i = j
    return np.concatenate(out)


def decode_palms(
    raw_boxes: np.ndarray, raw_scores: np.ndarray, min_score: float = PALM_MIN_SCORE
) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """Palm detections from the palm model's raw outputs.

    Parameters
    ----------
    raw_boxes : (2016, 18) ndarray
        Per anchor: box centre offset, width, height, 7 keypoint offsets, in
        pixels of the 192 x 192 input.
    raw_scores : (2016,) ndarray
        Logits.
    min_score : float

    Returns
    -------
    list of (score, box, keypoints)
        Best first, after weighted non-maximum suppression; ``box`` is
        ``xmin, ymin, width, height`` and ``keypoints`` (7, 2), all relative to
        the 192 x 192 input ([0, 1]).
    """
    raw_boxes = np.asarray(raw_boxes, np.float64).reshape(-1, 18)
    scores = 1.0 / (1.0 + np.exp(-np.clip(np.asarray(raw_scores, np.float64).ravel(), -100, 100)))
    anchors = palm_anchors()
    keep = np.nonzero(scores >= min_score)[0]
    if keep.size == 0:
        return []
    raw = raw_boxes[keep] / PALM_SIZE
    a = anchors[keep]
    centre = raw[:, 0:2] + a
    size = raw[:, 2:4]
    boxes = np.concatenate([centre - size / 2, centre + size / 2], 1)  # x0 y0 x1 y1
    kps = raw[:, 4:18].reshape(-1, 7, 2) + a[:, None, :]
    return _weighted_nms(scores[keep], boxes, kps)


def _iou(box: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    x0 = np.maximum(box[0], boxes[:, 0])
    y0 = np.maximum(box[1], boxes[:, 1])
    x1 = np.minimum(box[2], boxes[:, 2])
    y1 = np.minimum(box[3], boxes[:, 3])
    inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
    area = (box[2] - box[0]) * (box[3] - box[1])
    areas = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    union = area + areas - inter
    return np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)


def _weighted_nms(
    scores: np.ndarray, boxes: np.ndarray, kps: np.ndarray
) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """MediaPipe's WEIGHTED non-maximum suppression: the best remaining box
    and every box overlapping it by IoU > NMS_IOU are averaged, weighted by
    score (box corners and keypoints); the best one's score is kept."""
    order = np.argsort(-scores, kind="stable")
    out = []
    while order.size:
        best = order[0]
        sim = _iou(boxes[best], boxes[order])
        group = order[sim > NMS_IOU]
        group = group if group.size else order[:1]
        w = scores[group][:, None]
        box = (boxes[group] * w).sum(0) / w.sum()
        kp = (kps[group] * w[:, :, None]).sum(0) / w.sum()
        out.append(
            (float(scores[best]), np.array([box[0], box[1], box[2] - box[0], box[3] - box[1]]), kp)
        )
        order = order[sim <= NMS_IOU]
    return out


def rect_from_palm(palm: Palm) -> HandRect:
    """The hand rectangle MediaPipe crops for the landmark model (pixels).

    The palm box's centre, rotated so that wrist -> middle MCP (keypoints 0
    -> 2) points up, shifted by ``RECT_SHIFT_Y`` of its height along its own
    up direction, squared on its long side and scaled ``RECT_SCALE`` times.
    """
    x0, y0, w, h = palm.box
    cx, cy = x0 + w / 2, y0 + h / 2
    (ax, ay), (bx, by) = palm.keypoints[0], palm.keypoints[2]
    rot = _normalize_radians(np.pi / 2 - np.arctan2(-(by - ay), bx - ax))
    # shift (in the rectangle's own axes), then square and scale
    cx += -h * RECT_SHIFT_Y * np.sin(rot)
    cy += h * RECT_SHIFT_Y * np.cos(rot)
    side = max(w, h) * RECT_SCALE
    return HandRect(float(cx), float(cy), float(side), float(side), float(rot))


#: landmarks MediaPipe's landmarks-to-ROI step boxes (wrist, thumb base, the
#: MCP and PIP of each finger), and its box's scale and shift
ROI_LANDMARKS = (0, 1, 2, 3, 5, 6, 9, 10, 13, 14, 17, 18)
ROI_SCALE = 2.0
ROI_SHIFT_Y = -0.1


def rect_from_landmarks(lms: np.ndarray) -> HandRect:
    """The hand rectangle from a hand's landmarks, as MediaPipe makes it for
    the next frame: rotated by wrist -> middle MCP (0 -> 9), the box of
    :data:`ROI_LANDMARKS` in those axes, shifted by ``ROI_SHIFT_Y`` of its
    height, squared on its long side and scaled ``ROI_SCALE`` times."""
    lms = np.asarray(lms, np.float64)
    (ax, ay), (bx, by) = lms[0, :2], lms[9, :2]
    rot = _normalize_radians(np.pi / 2 - np.arctan2(-(by - ay), bx - ax))
    c, s = np.cos(rot), np.sin(rot)
    to_rect = np.array([[c, s], [-s, c]])  # image -> rectangle axes
    q = lms[list(ROI_LANDMARKS), :2] @ to_rect.T
    lo, hi = q.min(0), q.max(0)
    w, h = hi - lo
    centre = ((lo + hi) / 2) @ to_rect + h * ROI_SHIFT_Y * np.array([-s, c])
    side = float(max(w, h)) * ROI_SCALE
    return HandRect(float(centre[0]), float(centre[1]), side, side, float(rot))


def _normalize_radians(a: float) -> float:
    return float(a - 2 * np.pi * np.floor((a + np.pi) / (2 * np.pi)))


# ---------------------------------------------------------------------------
# the detector
# ---------------------------------------------------------------------------


@functools.cache
def _nets() -> tuple[TFLiteNet, TFLiteNet]:
    """The palm and landmark models (LiteRT or OpenCV's DNN: fingermouse.tflite_nets)."""
    return TFLiteNet(PALM_MODEL), TFLiteNet(LANDMARK_MODEL)


def available() -> bool:
    """Whether the learned detector can run here (a TFLite runtime and the models)."""
    try:
        _nets()
    except (RuntimeError, cv2.error):
        return False
    return True


def _warp(image: np.ndarray, corners: np.ndarray, size: int, border: int) -> np.ndarray:
    """The rotated rectangle with ``corners`` (as cv2.boxPoints gives them)
    warped to ``size`` x ``size``, as a (size, size, 3) float32 RGB image in
    [0, 1] (MediaPipe's ImageToTensorCalculator: corners onto corners)."""
    dst = np.array([[0, size], [0, 0], [size, 0], [size, size]], np.float32)
    m = cv2.getPerspectiveTransform(corners.astype(np.float32), dst)
    warped = cv2.warpPerspective(
        image, m, (size, size), flags=cv2.INTER_LINEAR, borderMode=border, borderValue=0
    )
    return cv2.cvtColor(warped, cv2.COLOR_BGR2RGB).astype(np.float32) / 255.0


def detect_palms(frame: np.ndarray, min_score: float = PALM_MIN_SCORE) -> list[Palm]:
    """Palms in a BGR frame, best first (pixels of the frame).

    Parameters
    ----------
    frame : (H, W, 3) ndarray of uint8
    min_score : float
    """
    palm_net, _ = _nets()
    h, w = frame.shape[:2]
    side = float(max(h, w))
    # letterbox: the centred square of the long side, zero outside the image
    corners = cv2.boxPoints(((w / 2, h / 2), (side, side), 0.0)).astype(np.float64)
    outs = list(palm_net.run(_warp(frame, corners, PALM_SIZE, cv2.BORDER_CONSTANT)).values())
    # by shape: OpenCV versions list the two outputs in different orders
    raw_boxes = next(o for o in outs if o.size == 18 * len(palm_anchors()))
    raw_scores = next(o for o in outs if o.size == len(palm_anchors()))
    off = np.array([w / 2 - side / 2, h / 2 - side / 2])
    out = []
    for score, box, kps in decode_palms(raw_boxes, raw_scores, min_score):
        out.append(
            Palm(
                score,
                np.array(
                    [box[0] * side + off[0], box[1] * side + off[1], box[2] * side, box[3] * side]
                ),
                kps * side + off,
            )
        )
    return out


def hand_landmarks(frame: np.ndarray, rect: HandRect) -> tuple[np.ndarray, float, float]:
    """The landmark model on one hand rectangle.

    Returns
    -------
    landmarks : (21, 3) ndarray
        ``x, y`` pixels of the frame, ``z`` in the scale of ``x``.
    presence, handedness : float
    """
    _, lm_net = _nets()
    outs = lm_net.run(_warp(frame, rect.corners(), LANDMARK_SIZE, cv2.BORDER_REPLICATE))
    raw = np.asarray(outs["Identity"], np.float64).reshape(21, 3) / LANDMARK_SIZE
    presence = float(np.ravel(outs["Identity_1"])[0])
    handedness = float(np.ravel(outs["Identity_2"])[0])
    # MediaPipe's LandmarkProjectionCalculator: rotate about the centre, scale, shift
    x, y = raw[:, 0] - 0.5, raw[:, 1] - 0.5
    c, s = np.cos(rect.rotation), np.sin(rect.rotation)
    out = np.empty((21, 3))
    out[:, 0] = (c * x - s * y) * rect.width + rect.x
    out[:, 1] = (s * x + c * y) * rect.height + rect.y
    out[:, 2] = raw[:, 2] / LANDMARK_Z_SCALE * rect.width
    return out, presence, handedness


def detect_hands(
    frame: np.ndarray, max_hands: int = 2, min_score: float = PALM_MIN_SCORE
) -> list[Hand]:
    """Palm detection, then landmarks for up to ``max_hands`` palms.

    Parameters
    ----------
    frame : (H, W, 3) ndarray of uint8
        BGR image.

    Returns
    -------
    list of Hand
        Those with presence >= :data:`MIN_PRESENCE`, in palm-score order.
    """
    return _hands(frame, max_hands, min_score, wide=False)


def _hands(
    frame: np.ndarray, max_hands: int, min_score: float, wide: bool, palms: list | None = None
) -> list[Hand]:
    """:func:`detect_hands`; with ``wide``, a palm whose usual crop gives no
    pointing index scoring :data:`WIDE_BELOW` is tried again on a wider crop
    (:func:`_wide_hand`). The palms found are appended to ``palms`` if given."""
    frame = np.asarray(frame)
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
        raise ValueError(f"frame must be (H, W, 3) uint8 BGR, got {frame.shape} {frame.dtype}")
    hands = []
    found = detect_palms(frame, min_score)
    if palms is not None:
        palms.extend(found)
    for palm in found[:max_hands]:
        rect = rect_from_palm(palm)
        lms, presence, handed = hand_landmarks(frame, rect)
        hand = Hand(lms, presence, handed, palm, rect) if presence >= MIN_PRESENCE else None
        if wide and (hand is None or finger_from_landmarks(lms, presence).score < WIDE_BELOW):
            hand = _wide_hand(frame, palm, rect, hand)
        if hand is not None:
            hands.append(hand)
    return hands


def _wide_hand(frame: np.ndarray, palm: Palm, rect: HandRect, hand: Hand | None) -> Hand | None:
    """The landmarks on the palm's rectangle widened to :data:`WIDE_RECT_SCALE`
    and then on the rectangle made from those landmarks (MediaPipe's own next
    crop), when that hand's index scores higher as a pointing finger than
    ``hand``'s (the palm's usual crop; None when its presence was too low)."""
    k = WIDE_RECT_SCALE / RECT_SCALE
    lms, _, _ = hand_landmarks(frame, replace(rect, width=rect.width * k, height=rect.height * k))
    again = rect_from_landmarks(lms)
    lms, presence, handed = hand_landmarks(frame, again)
    if presence < MIN_PRESENCE:
        return hand
    if hand is not None:
        before = finger_from_landmarks(hand.landmarks, hand.presence).score
        if finger_from_landmarks(lms, presence).score <= before:
            return hand
    return Hand(lms, presence, handed, palm, again)


# ---------------------------------------------------------------------------
# from landmarks to the tracker's finger
# ---------------------------------------------------------------------------

#: our fingertip lies past MediaPipe's tip landmark (8), which sits inside the
#: fingertip pad, by this fraction of the DIP -> TIP segment
TIP_EXTENSION = 0.15
#: finger width as a fraction of the proximal (MCP -> PIP) length
WIDTH_FRACTION = 0.45


#: the index landmarks re-computed on the rectangle made from the landmarks
#: move by at most this (proximal lengths) on a settled hand (cue 1), and by
#: SETTLED_MAX and more on one that is not (cue 0)
SETTLED_OK, SETTLED_MAX = 0.05, 0.10


def _ramp(x: float, lo: float, hi: float) -> float:
    return float(np.clip((x - lo) / (hi - lo), 0.0, 1.0))


def _combine(cues: dict[str, float]) -> float:
    """sqrt(geometric mean x minimum) of the cues (as fingermouse.autoinit
    scores): one bad cue weighs more than in a plain mean."""
    vals = np.clip(np.array(list(cues.values()), float), 0.0, 1.0)
    if vals.size == 0 or np.any(vals <= 0):
        return 0.0
    return float(np.sqrt(np.exp(np.mean(np.log(vals))) * vals.min()))


def finger_from_landmarks(lms: np.ndarray, presence: float = 1.0) -> HandDetection:
    """The tracker's finger from a hand's 21 landmarks.

    Points: MediaPipe's index MCP, PIP, DIP and its tip moved out along DIP ->
    TIP by :data:`TIP_EXTENSION` (our tip is the far end of the finger).
    ``flex_sign``: the curled fingers (middle, ring, little) lie on the palm
    side, toward which flexion turns the finger; the palm side is
    ``flex_sign * (-dy, dx)`` of the MCP -> TIP direction.

    Score: ``presence`` times cues in [0, 1] for a pointing index seen well
    enough to track: straight in the image (the turn at PIP and DIP), not
    foreshortened (its image length against the middle finger's MCP ->
    wrist length, which is about its own length), and sticking out past the
    other fingers (its tip farther from the wrist than theirs).
    """
    lms = np.asarray(lms, np.float64)
    p = lms[list(INDEX), :2].copy()
    p[3] = p[3] + TIP_EXTENSION * (p[3] - p[2])
    seg = np.diff(p, axis=0)
    lens = np.linalg.norm(seg, axis=1)
    d = (p[3] - p[0]) / max(float(np.linalg.norm(p[3] - p[0])), 1e-9)
    nrm = np.array([-d[1], d[0]])
    rest = lms[list(CURLED), :2] - p[0]
    side = float(np.mean(rest @ nrm))
    flex = 1 if side >= 0 else -1
    # cues
    ang = [
        float(
            np.degrees(
                np.arccos(np.clip(seg[i] @ seg[i + 1] / max(lens[i] * lens[i + 1], 1e-9), -1, 1))
            )
        )
        for i in (0, 1)
    ]
    palm_len = float(np.linalg.norm(lms[9, :2] - lms[0, :2]))
    extent = float(lens.sum()) / max(palm_len, 1e-9)
    wrist = lms[0, :2]
    reach = float(np.linalg.norm(p[3] - wrist))
    others = max(float(np.linalg.norm(lms[j, :2] - wrist)) for j in (12, 16, 20))
    cues = {
        "presence": float(np.clip(presence, 0.0, 1.0)),
        "straight": _ramp(max(ang), 60.0, 25.0),
        "extent": _ramp(extent, 0.45, 0.8),
        "pointing": _ramp(reach / max(others, 1e-9), 0.95, 1.2),
    }
    return HandDetection(p, flex, _combine(cues), WIDTH_FRACTION * float(lens[0]), cues)


def find_finger(
    frame: np.ndarray, *, max_hands: int = 2, wide: bool = True, palms: list | None = None
) -> HandDetection | None:
    """The best pointing index finger in a BGR frame by the learned detector.

    Parameters
    ----------
    frame : (H, W, 3) ndarray of uint8
        BGR image.
    max_hands : int
        Palms whose landmarks are computed (best palm scores first).
    wide : bool
        Where a palm's usual crop gives no pointing index, try a wider crop
        (:data:`WIDE_RECT_SCALE`).
    palms : list, optional
        The palms the palm model found (:class:`Palm`) are appended to it.

    Returns
    -------
    HandDetection or None
        The hand whose index finger scores highest, or None when no hand is
        found (or the score is 0).
    """
    best: HandDetection | None = None
    for hand in _hands(frame, max_hands, PALM_MIN_SCORE, wide, palms):
        det = finger_from_landmarks(hand.landmarks, hand.presence)
        if det.score > 0:
            # settled: the landmarks again on the rectangle made from them
            # agree (a hand moving into view or blurred gives landmarks that
            # move when re-cropped; a start from those drifts on cam0_test)
            again, _, _ = hand_landmarks(frame, rect_from_landmarks(hand.landmarks))
            moved = np.linalg.norm(again[list(INDEX), :2] - hand.landmarks[list(INDEX), :2], axis=1)
            proximal = max(float(np.linalg.norm(det.points[1] - det.points[0])), 1e-9)
            cues = det.cues | {
                "settled": _ramp(float(moved.max()) / proximal, SETTLED_MAX, SETTLED_OK)
            }
            det = replace(det, cues=cues, score=_combine(cues))
        det = HandDetection(det.points, det.flex_sign, det.score, det.width, det.cues, hand)
        if best is None or det.score > best.score:
            best = det
    if best is None or best.score <= 0:
        return None
    return best


#: a detection this many proximal lengths inside the frame can start a track
#: (``fingermouse.params.RecoveryParams.refind_margin``)
START_MARGIN = 0.25
#: at start-up, the fallback's detections must agree on this many frames in a
#: row. Three cut the wrong starts of 60-frame cuts of the desk and
#: skin_surfaces tuning seeds (each detection scored against the truth,
#: starts replayed) from 16 to 9 of 40 clips, but on the desk tuning seeds
#: cut to 90 frames the hand found by its motion agrees on two frames before
#: a press, and a third lands in the press: tracked 0.813 -> 0.746 (both
#: with autoinit_measure.PROPORTION_TRIED on; desk_0001, 0003, 0012 lost)
FALLBACK_START_FRAMES = 2
#: while the learned detector's last answer was not a confident pointing
#: finger, it is asked on one call in this many (the fallback answers the
#: others): on our rendered hands it gave no confident finger (its palm
#: model does fire; until session 11's wider crop, WIDE_RECT_SCALE, the
#: landmarks were wrong) and cost 74-135 ms of CPU a call on top of the
#: fallback's 25-54; once it answers confidently it is asked on every call
#: again (so two consecutive calls can agree)
LEARNED_EVERY = 4
#: at start-up, two consecutive fallback detections not found by their
#: motion also agree when they have the same shape (every joint within
#: ``agree`` once both are centred) and moved by at most this many proximal
#: lengths
STILL_SHIFT = 0.15
#: before a start, while the learned detector's last call found a palm, it is
#: asked on every call, not one in LEARNED_EVERY (its cost is before a start only)
PALM_EVERY = True
#: after a start from the fallback while the learned detector sees a palm,
#: this many next calls ask it first, with the wider crop: a confident
#: learned answer then overrides a fallback start that disagrees (with the
#: tracker's start-up check, ``RecoveryParams.start_checks``). Off (0): with
#: 2 and a check 6 frames after the start no wrong tuning start was taken
#: back, and on the standard scene fast_blur the wide crop's answers
#: restarted a right track (0.977 -> 0.973; with the check 0.963)
PROBATION_CALLS = 0
#: at start-up a confident learned detection also agrees with one of the last
#: this many calls' (the same shape moved by LEARNED_GAP_SHIFT proximal
#: lengths a call at most), not only the previous call's: the wider crop's
#: right answers on rendered hands come every 2-3 frames (skin_surfaces_0019,
#: 90 frames: right at 10, 13, 16; the fallback's thumb started at 24); 1: off
LEARNED_GAP = 4
LEARNED_GAP_SHIFT = 0.35
#: the same for the fallback's detections (:meth:`StableFinder._earlier_fallback`)
FALLBACK_GAP = 1


class StableFinder:
    """A finger finder for one video: the learned detector first, a fallback after.

    Parameters
    ----------
    min_score : float
        Learned detections (and the fallback's) below this are not returned.
    agree : float
        At start-up, two consecutive learned detections agree when every
        joint moved by at most this many proximal lengths.
    fallback : callable, optional
        ``fallback(frame) -> detection | None``, asked where the learned
        detector finds no confident pointing finger (e.g. the model-based
        ``fingermouse.autoinit`` search: the learned detector often does not fire
        on our rendered hands), and always where it cannot run.
    learned_every : int
        While the learned detector's last answer was not confident, it is
        asked on one call in this many only (the first call always); after
        a confident answer, on every call (:data:`LEARNED_EVERY`; 1: always).
    still_shift : float
        At start-up, two consecutive fallback detections not found by their
        motion agree also when they have the same shape and moved by at most
        this many proximal lengths (:data:`STILL_SHIFT`; found by motion:
        ``agree_shift``). See :meth:`_agree`.
    palm_every : bool
        Before a start, while the learned detector's last call found a palm,
        it is asked on every call, not one in ``learned_every``
        (:data:`PALM_EVERY`).
    probation : int
        After a start from the fallback while the learned detector sees a
        palm, it is asked first, with the wider crop, on this many next calls
        (:data:`PROBATION_CALLS`): the tracker's start-up check
        (``RecoveryParams.start_checks``) then gets its answer, and a
        confident one that disagrees restarts the track.
    learned_gap, fallback_gap : int
        At start-up, a confident learned (fallback) detection also agrees
        with one of the last this many calls' (:data:`LEARNED_GAP`,
        :data:`FALLBACK_GAP`; :meth:`_earlier_agreeing`).

    Notes
    -----
    Until it has answered once, a learned detection is returned only when it
    agrees with the previous call's (so tracking starts from a frame where
    the landmarks have settled, not from a hand still moving into view: on
    cam0_test a start from the first detection, two frames earlier, drifts);
    otherwise it is remembered and None is returned, without asking the
    fallback. Those calls are on consecutive frames (the finger is searched
    in every frame until found). After the first answer every confident
    detection is returned: the tracker's later calls (re-finding after a
    loss, the doubt check every 15 frames) are not on consecutive frames, and
    the tracker checks them itself.
    """

    def __init__(
        self,
        min_score: float = 0.6,
        agree: float = 0.15,
        agree_shift: float = 1.0,
        fallback: Callable[[np.ndarray], Any] | None = None,
        fallback_frames: int = FALLBACK_START_FRAMES,
        learned_every: int = LEARNED_EVERY,
        still_shift: float = STILL_SHIFT,
        palm_every: bool = PALM_EVERY,
        probation: int = PROBATION_CALLS,
        learned_gap: int = LEARNED_GAP,
        fallback_gap: int = FALLBACK_GAP,
    ) -> None:
        self.min_score = min_score
        #: calls; the confident learned (fallback) detections of the last calls
        self.learned_gap, self.fallback_gap = max(1, int(learned_gap)), max(1, int(fallback_gap))
        self._calls = 0
        self._recent: list[tuple[int, Any]] = []
        self._recent_fallback: list[tuple[int, Any]] = []
        self.still_shift = still_shift
        self.learned_every = max(1, int(learned_every))
        #: calls since the learned detector was last asked, and whether its
        #: last answer was confident
        self._since_learned = self.learned_every - 1
        self._learned_hot = False
        #: before a start, the learned detector is asked on every call while
        #: its last call found a palm (``palm_every``)
        self.palm_every = palm_every
        #: (the call, its palms) of the learned detector's last call
        self._palm_seen, self._palms = False, (0, [])
        #: the last call asked it only because of ``palm_every`` or ``probation``
        self._eager = False
        #: calls left, after a start from the fallback, on which the learned
        #: detector is asked first and with the wider crop (``probation``)
        self.probation = max(0, int(probation))
        self._probation_left = 0
        self.agree = agree
        self.agree_shift = agree_shift
        self.fallback = fallback
        self.fallback_frames = max(2, int(fallback_frames))
        #: the fallback's agreeing detections on the last frames, at start-up
        self._run = 0
        #: whether the learned detector can run (None: not yet looked at, so
        #: that making a finder does not load the networks)
        self.learned: bool | None = None
        self._last: HandDetection | None = None
        self._last_fallback: Any = None
        self._last_fallback_frame: np.ndarray | None = None
        #: (earlier frame, its detection, the confirming detection) of a
        #: fallback start, until :meth:`take_start` takes it
        self._start: tuple[np.ndarray, Any, Any] | None = None
        self.started = False

    def __call__(self, frame: np.ndarray) -> Any:
        if self.learned is None:
            self.learned = available()
        self._calls += 1
        det = self._ask_learned(frame)
        if det is None or det.score < self.min_score:
            self._last = None
            return self._returned(self._fall_back(frame), frame)
        if self.started:
            return self._returned(det, frame)
        last, self._last = self._last, det
        earlier = self._earlier_agreeing(det)
        if last is None and self._eager:
            # asked only because it saw a palm (``palm_every``): the
            # fallback is asked too, and its agreeing start is not held up
            # (the standard scene distractor: a learned start at 0.66 on
            # frame 2 instead of the colour search's at 1.0 on frame 1,
            # tracked 0.997 -> 0.913)
            found = self._returned(self._fall_back(frame), frame)
            if found is not None or earlier is None:
                return found
        length = float(np.linalg.norm(det.points[1] - det.points[0]))
        if earlier is not None or (last is not None and np.all(
            np.linalg.norm(det.points - last.points, axis=1) <= self.agree * length
        )):  # fmt: skip
            self.started = True
            return self._returned(det, frame)
        return None

    def _earlier_agreeing(self, det: HandDetection) -> HandDetection | None:
        """An earlier confident learned detection (:data:`LEARNED_GAP`) that
        agrees with ``det``, or None; ``det`` is remembered."""
        self._recent, found = self._earlier(
            self._recent, self.learned_gap, det, lambda gap: min(1.0, LEARNED_GAP_SHIFT * gap)
        )
        return found

    def _earlier(self, recent: list, window: int, det: Any, allowed: Callable) -> tuple:
        """(``recent`` of the last ``window`` calls and ``det``, the latest 2+ calls back
        with the same shape moved by ``allowed(calls between)`` L at most)."""
        recent = [(c, d) for c, d in recent if self._calls - c < window]
        n, p = self._calls, det.points
        earlier = [
            d for c, d in recent if n - c >= 2 and self._agree(p, d.points, shift=allowed(n - c))
        ]
        return recent + [(n, det)], (earlier[-1] if earlier else None)

    def _ask_learned(self, frame: np.ndarray) -> HandDetection | None:
        """The learned detector's answer, when it is asked on this call
        (``learned_every``), else None."""
        if not self.learned:
            return None
        self._since_learned += 1
        on_probation = self._probation_left > 0
        self._probation_left = max(0, self._probation_left - 1)
        eager = on_probation or (self.palm_every and self._palm_seen and not self.started)
        self._eager = eager and not self._learned_hot and self._since_learned < self.learned_every
        if not (self._learned_hot or eager) and self._since_learned < self.learned_every:
            return None
        self._since_learned = 0
        # the wider crop at start-up only (and on probation after a fallback
        # start): after a start, on the ASL clip its answers on curled hands
        # restarted the track (key agreement 0.696 -> 0.594; curled frames
        # 0.661 -> 0.483)
        palms: list = []
        det = find_finger(frame, wide=on_probation or not self.started, palms=palms)
        self._palm_seen, self._palms = bool(palms), (self._calls, palms)
        self._learned_hot = det is not None and det.score >= self.min_score
        return det

    def _returned(self, found: Any, frame: np.ndarray) -> Any:
        """``found``, after telling the fallback (its ``reset()``, if it has
        one: the motion cue's frames) that a track starts from it, when it
        lies inside the frame as a start must (``RecoveryParams.refind_margin``
        proximal lengths from the border; the tracker does not restart from
        a finger cut off at the border, and the cue's frames are still
        needed then)."""
        reset = getattr(self.fallback, "reset", None)
        if found is None or reset is None:
            return found
        p = np.asarray(found.points, float)
        margin = START_MARGIN * float(np.linalg.norm(p[1] - p[0]))
        h, w = frame.shape[:2]
        if (
            np.all(p >= margin)
            and np.all(p[:, 0] <= w - 1 - margin)
            and np.all(p[:, 1] <= h - 1 - margin)
        ):
            reset()
        return found

    def _fall_back(self, frame: np.ndarray) -> Any:
        if self.fallback is None:
            return None
        found = self.fallback(frame)
        if found is None or found.score < self.min_score:
            self._last_fallback = self._last_fallback_frame = None
            self._run = 0
            return None
        if not self.started:
            # at start-up the fallback's detection, too, must agree with the
            # previous frames' (on cam1_test the model-based search scores the
            # forearm once, at frame 9, and tracking would start there), on
            # ``fallback_frames`` frames in a row: a press bends the finger
            # for several frames, and a bent finger read as a short straight
            # one agrees with itself from one frame to the next
            last, self._last_fallback = self._last_fallback, found
            last_frame, self._last_fallback_frame = self._last_fallback_frame, frame.copy()
            moving = "outline" in getattr(found, "cues", {})  # found by its motion
            earlier = self._earlier_fallback(found, moving)
            if last is None or not self._agree(found.points, last.points, moving):
                self._run = 1
                if earlier is None:
                    return None
                last = None  # (agrees with an earlier call's: starts on this frame)
            else:
                self._run += 1
                if self._run < self.fallback_frames:
                    return None
            p = np.asarray(found.points, float)
            if last is not None and np.all(
                np.linalg.norm(p - np.asarray(last.points, float), axis=1)
                <= self.agree * np.linalg.norm(p[1] - p[0])
            ):
                assert last_frame is not None
                # (a finger that moved between the two starts on this frame:
                # the track would have to catch up a move from rest)
                self._start = (last_frame, last, found)
            self._last_fallback_frame = None
            # the learned detector sees a palm, but no pointing finger yet:
            # on the next calls (the tracker's doubt checks) it is asked first
            self._probation_left = self.probation if self._palm_seen else 0
        self.started = True
        return found

    def _earlier_fallback(self, found: Any, moving: bool) -> Any:
        """As :meth:`_earlier_agreeing` for the fallback's (two agreeing frames;
        :meth:`_agree`'s shift times the calls between, up to ``agree_shift``)."""
        one = self.agree_shift if moving else self.still_shift
        self._recent_fallback, earlier = self._earlier(
            self._recent_fallback, self.fallback_gap, found,
            lambda gap: min(one * gap, max(one, self.agree_shift)),
        )  # fmt: skip
        return earlier if self.fallback_frames == 2 else None

    def take_start(self, points: Any) -> tuple[np.ndarray, Any] | None:
        """The earlier frame and its detection of the agreeing pair that has
        just started a track from the fallback, when ``points`` are the
        confirming detection's (else None); given once.

        A track can start there, on the frame before, and catch up on this
        one (:meth:`fingermouse.tracker.FingerTracker.initialize` does): the
        agreement then delays the first output by a frame but not the
        track's start. Starting a frame later changed the tracks downstream
        (standard scenes, seed 0: ``lighting`` double-click F1 1.0 -> 0.667
        from a 15 px glitch before a press, ``fast_blur`` 1.0 -> 0.8).
        """
        start, self._start = self._start, None
        if start is None:
            return None
        frame, earlier, confirming = start
        p = np.asarray(points, float)
        same = p.shape == np.shape(confirming.points)
        if not same or not np.allclose(p, confirming.points, rtol=0.0, atol=0.01):
            return None
        return frame, earlier

    def _agree(
        self, points: np.ndarray, last: np.ndarray, moving: bool = False, shift: float = 0.0
    ) -> bool:
        """Two consecutive fallback detections agree: every joint within
        ``agree`` proximal lengths; or, for detections found by their motion
        (``moving``), the same finger shape (every joint within ``agree``
        proximal lengths once both are centred on their joints' mean) moved
        by at most ``agree_shift`` proximal lengths. A hand found by its
        motion is moving: desk_0003 of the scene families, cut to 90 frames,
        is found right on frames 8 and 9, 0.3 proximal lengths apart, and
        the track started from two agreeing wrong detections at 12-13 when
        they had to stand still. Elsewhere the same shape may move by at most
        ``still_shift`` proximal lengths (:data:`STILL_SHIFT`): on
        skin_surfaces_0011 (90 frames) the finger is found right by colour
        on frames 19 and 20 only, 0.14 L apart, and the track started wrong
        at frame 27 (0.000 -> 0.778 tracked); allowing ``agree_shift``
        (1 L) there too started camera_0017 on a finger moving 0.17-0.26 L
        a frame, which drifts (0.811 -> 0.567). ``shift`` > 0 (detections
        a few calls apart): the same shape moved by at most that much."""
        p, q = np.asarray(points, float), np.asarray(last, float)
        length = float(np.linalg.norm(p[1] - p[0]))
        if not shift and np.all(np.linalg.norm(p - q, axis=1) <= self.agree * length):
            return True
        moved = p.mean(0) - q.mean(0)
        same = np.all(np.linalg.norm((p - q) - moved, axis=1) <= self.agree * length)
        allowed = shift or (self.agree_shift if moving else self.still_shift)
        return bool(same and np.hypot(*moved) <= allowed * length)


__all__ = [
    "Hand",
    "HandDetection",
    "HandRect",
    "StableFinder",
    "Palm",
    "available",
    "decode_palms",
    "detect_hands",
    "detect_palms",
    "find_finger",
    "finger_from_landmarks",
    "hand_landmarks",
    "palm_anchors",
    "rect_from_palm",
]
