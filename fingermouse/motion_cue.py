"""What moved: a cue for finding the finger where its colour is the background's.

The model-based finder (:func:`fingermouse.autoinit.find_finger`) looks for
a finger-shaped protrusion of skin-coloured pixels. On a wood desk, a face
or an arm of the hand's own colour every pixel is skin-coloured and nothing
stands out (``desk_0003`` of the scene families: the finger's mean (Y, Cr,
Cb) is (128, 148, 105), the frame border's (129, 147, 104)). But a pointing
hand moves and the background does not: :class:`MotionCue` keeps the last
few frames it was given, takes their per-pixel median as the background, and
returns the pixels of the newest frame that differ from it. The hand's shading
and the background's texture (wood grain, the face's features) differ even
where their mean colours are equal, so the difference covers the hand; it is
smoothed and closed so that a fragmented difference (grain lines through a
smooth hand) becomes one region.

The median is of at most :data:`MEDIAN_OF` frames spread over the last
:data:`HISTORY` given (a short span at first, 0.8 s at 30 fps once full),
and a mask is given from the third frame on. The cue needs the hand to have
moved off most of the pixels it covered in those frames; a hand held still
is in the median and gives nothing (then the colour searches alone run).
Frames are given in order by whoever asks for a finger: at start-up and
while the finger is lost, every frame; the doubt checks in between (frames
15 or more apart, which is a good background).

Two guards against a *ghost*, the place the hand has left while the median
still holds it: a moved pixel must also differ from the oldest frame kept,
and :meth:`MotionCue.edge_support` scores a found finger by how much of its
outline is an edge of the newest frame rather than of the median (fingers
where they are: 0.60-0.78 on desk_0003 and skin_surfaces_0005 of the scene
families; where the hand had been: 0.13-0.31).

Only the luminance is compared, at the coarse search's resolution (the
frame shrunk by an integer factor to about 288 px): about 10 ms of CPU per
call for 640x480 (the median of 9 frames of 320x240).
"""

from __future__ import annotations

from collections import deque

import cv2
import numpy as np

#: frames kept, frames needed before a mask is given, and how many of those
#: kept (spread over them, the newest included) give the background median
HISTORY = 24
MIN_FRAMES = 3
MEDIAN_OF = 9
#: a pixel moved where its smoothed luminance difference to the median
#: exceeds this (levels) and NOISE_FACTOR times the frame's median difference
MIN_DIFF = 8.0
NOISE_FACTOR = 4.0
#: a moved pixel must also differ from the oldest frame kept (against ghosts)
OLDEST_TOO = True
#: smoothing of the difference (pixels of the coarse image)
BLUR_SIGMA = 1.0
#: closing radius (coarse pixels) joining a fragmented difference into one region
CLOSE_RADIUS = 2
#: more of the frame than this moved: a light change or a camera move, not a hand
MAX_FRACTION = 0.5
#: less than this moved: nothing to search
MIN_FRACTION = 0.002


def work_factor(shape: tuple[int, ...], side: int) -> int:
    """The integer factor that shrinks an image of ``shape`` to about ``side``
    pixels on its longer side (1 if that would leave less than 16 px)."""
    h, w = shape[:2]
    f = max(1, int(np.floor(max(h, w) / side + 0.5)))
    return f if min(h, w) // f >= 16 else 1


def shrink(image: np.ndarray, f: int) -> np.ndarray:
    """``image`` shrunk by the integer factor ``f`` (area averaging; the image
    cropped to a multiple of ``f`` first, which keeps OpenCV on its fast path)."""
    if f == 1:
        return image
    h, w = image.shape[:2]
    return cv2.resize(
        image[: h - h % f, : w - w % f], (w // f, h // f), interpolation=cv2.INTER_AREA
    )


class MotionCue:
    """The pixels of each new frame that differ from the recent frames' median.

    Parameters
    ----------
    side : int
        The longer side the frames are shrunk to (an integer factor), about.
    history, min_frames : int
        Frames kept; frames needed before a mask is returned.

    Notes
    -----
    Call it with each frame, in order; :meth:`reset` forgets the frames (when
    a track starts: the frames of a later re-find should not be compared
    with the hand where it was found). A frame of another size resets it too.
    """

    def __init__(self, side: int = 288, history: int = HISTORY, min_frames: int = MIN_FRAMES):
        if history < 3 or not 2 <= min_frames <= history:
            raise ValueError("need history >= 3 and 2 <= min_frames <= history")
        self.side = side
        self.history = history
        self.min_frames = min_frames
        self._frames: deque[np.ndarray] = deque(maxlen=history)
        self._shape: tuple[int, ...] | None = None
        #: (factor, newest grey, background median) of the last mask given
        self._last: tuple[int, np.ndarray, np.ndarray] | None = None

    def reset(self) -> None:
        """Forget the frames kept."""
        self._frames.clear()
        self._shape = None
        self._last = None

    def __len__(self) -> int:
        return len(self._frames)

    def __call__(self, frame: np.ndarray) -> np.ndarray | None:
        """Add a BGR frame; the moved pixels of it, or None.

        Returns
        -------
        (h, w) ndarray of uint8 or None
            255 where the frame moved, at the frame's size shrunk by
            :func:`work_factor`; None while fewer than ``min_frames`` frames
            are kept, or when almost nothing or too much of the frame moved
            (then the kept frames are forgotten as well).
        """
        if self._shape != frame.shape:
            self.reset()
            self._shape = frame.shape
        f = work_factor(frame.shape, self.side)
        grey = cv2.cvtColor(shrink(frame, f), cv2.COLOR_BGR2GRAY)
        self._frames.append(grey)
        self._last = None
        n = len(self._frames)
        if n < self.min_frames:
            return None
        # the median of at most MEDIAN_OF frames spread over all those kept:
        # a short span at first, up to ``history`` frames later
        pick = np.unique(np.round(np.linspace(0, n - 1, min(n, MEDIAN_OF))).astype(int))
        k = len(pick) // 2
        bg = np.partition(np.stack([self._frames[i] for i in pick]), k, axis=0)[k]
        diff = cv2.GaussianBlur(cv2.absdiff(grey, bg).astype(np.float32), (0, 0), BLUR_SIGMA)
        if float(np.mean(diff > MIN_DIFF)) > MAX_FRACTION:
            # the whole frame changed (light, a camera move): start again
            self.reset()
            self._shape = frame.shape
            self._frames.append(grey)
            return None
        thr = max(MIN_DIFF, NOISE_FACTOR * float(np.median(diff)))
        moved_px = diff > thr
        if OLDEST_TOO:
            # and unlike the oldest frame kept: where the hand was in most
            # frames and has left, the median is the hand and the newest
            # frame the background again (a "ghost"); the oldest frame then
            # often shows the background too
            old = cv2.GaussianBlur(
                cv2.absdiff(grey, self._frames[0]).astype(np.float32), (0, 0), BLUR_SIGMA
            )
            moved_px &= old > thr
        r = CLOSE_RADIUS
        disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        moved = cv2.morphologyEx(moved_px.astype(np.uint8) * 255, cv2.MORPH_CLOSE, disc)
        if float(np.mean(moved)) / 255.0 < MIN_FRACTION:
            return None
        self._last = (f, grey, bg)
        return moved

    def edge_support(self, points: np.ndarray, width: float) -> float | None:
        """How much of a finger's outline is an edge of the newest frame rather
        than of the background median, in [0, 1]; None without a mask.

        ``points`` are the finger's joints (``mcp``, ``pip``, ``dip``, ``tip``,
        pixels of the full frame last given) and ``width`` its width (pixels).
        Along the free part (pip -> tip) and round the tip, the luminance
        gradient across the outline is summed in the newest frame (``e_new``)
        and in the median (``e_bg``); the result is ``e_new / (e_new + e_bg)``.
        A finger seen where it is now has its outline in the newest frame; a
        "ghost" (where the hand was while the median was taken and has left)
        has it in the median only.
        """
        if self._last is None:
            return None
        f, grey, bg = self._last
        p = np.asarray(points, float)[1:] / f
        hw = 0.5 * width / f
        xs, ns = [], []
        for a, b in zip(p[:-1], p[1:], strict=True):
            d = b - a
            length = float(np.hypot(*d))
            if length < 1e-6:
                continue
            d /= length
            n = np.array([-d[1], d[0]])
            for t in np.linspace(0.0, 1.0, max(3, int(length / 2.0)), endpoint=False):
                c = a + t * (b - a)
                xs += [c + hw * n, c - hw * n]
                ns += [n, -n]
            if b is p[-1]:
                for ang in np.linspace(-60.0, 60.0, 5):
                    r = np.radians(ang)
                    u = np.cos(r) * d + np.sin(r) * n
                    xs.append(b + 0.5 * hw * u)
                    ns.append(u)
        if not xs:
            return None
        at = np.array(xs, np.float32)
        nn = np.array(ns, np.float32)

        def across(img: np.ndarray) -> float:
            sm = cv2.GaussianBlur(img, (0, 0), 1.0).astype(np.float32)
            gx = cv2.Sobel(sm, cv2.CV_32F, 1, 0, ksize=3)
            gy = cv2.Sobel(sm, cv2.CV_32F, 0, 1, ksize=3)
            mx = at[:, 0].reshape(-1, 1)
            my = at[:, 1].reshape(-1, 1)
            sx = cv2.remap(gx, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)[:, 0]
            sy = cv2.remap(gy, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)[:, 0]
            return float(np.abs(sx * nn[:, 0] + sy * nn[:, 1]).sum())

        e_new, e_bg = across(grey), across(bg)
        return e_new / max(e_new + e_bg, 1e-6)


__all__ = ["MotionCue", "shrink", "work_factor"]
