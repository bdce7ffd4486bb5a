"""What ``--init auto``'s finder watches between its calls (:class:`WatchingFinder`).

**A track on nothing.** A track left on the background after the hand has
gone keeps a confidence of 0.3-0.8 (its likelihood against the reference it
learned on the finger: skin and weak edges are everywhere), above the
tracker's loss bar, so the tracker never searches every frame for the
returning finger; only its doubt check, every 15 frames, asks the finder,
whose "nothing" left the track as it was (docs/autoinit.md, "A track on
nothing"). :class:`Stillness` keeps the finder's previous call's frame (small,
grey) and gives what moved in each new one since. Where the finder finds
nothing after a start it answers with a :class:`NoHand` holding that map. The
tracker asks it (:meth:`NoHand.still_at`) whether nothing moved around the
tracked finger over the finder's last two calls (STILL_CALLS: the doubt
checks before, 30 or more frames back, or the call of the start) while the
key is up: a finger that is there moves in that time, the empty desk does
not, nor does a track stuck on the background while the hand moves
elsewhere. The tracker then counts the finger as lost and asks the finder
on every frame, as after any loss. A
:class:`NoHand` is falsy and scores 0, so nothing takes it for a detection.
Its cost: one small difference image per finder call (under 1 ms) and a
box's mean at a doubt check, nothing on the frame path.

**A start that moved.** A start confirmed by detections that moved (learned
answers a few calls apart, a hand found by its motion) began at rest, and a
finger moving 10 px a frame was lost a few frames later. Now the finger's
image motion from the previous call's frame (Lucas-Kanade on its joints, as
the tracker's re-find does) places it on that frame, and the tracker learns
there and tracks the start's frame (``take_start``): the track comes in with
the finger's speed. A learned pair on consecutive frames starts as before.

**A turning finger's start** (session 15). Two detections before a start
also agree when they have the same shape once turned about their centres
(:data:`TURN_DEG`). The fallback's agreeing a few calls apart, as the
learned detector's do, is built and off (:data:`FALLBACK_GAP`).

**No key held down on nothing** (session 15). A still track with the key down
is on nothing, too, where the palm model finds no palm in the frame
(:data:`KEY_DOWN_PALM`): a press held still shows the palm model its hand.

**A bent finger's motion answer measured against the palm** (session 16).
Before a start, what moves is often a press, and the motion search reads the
bent finger as its proximal or middle phalanx (short, or backwards). The
learned detector's palm model, asked at start-up anyway, sees that hand: a
motion answer shorter than :data:`PALM_SCALE` palm boxes (mcp -> tip) near
that palm is refused, and one of a rendered hand's scale
(:data:`PALM_BAR_SCALE`) starts from the finder's bar rather than the motion
search's higher one (:data:`PALM_SCALE_BAR`). No
extra network runs; without a palm on the frame or the one before, nothing
changes.

**A hand that has gone** (session 17). What moved over the last two calls
may be the hand leaving: a track with the key up also counts as on nothing
where nothing moved since the previous call alone, at the track and in the
frame, and the palm model finds no palm (:data:`LEFT_NO_PALM`).
"""

from __future__ import annotations

from dataclasses import dataclass, is_dataclass, replace
from typing import Any

import cv2
import numpy as np

from fingermouse import hand_detector as hd
from fingermouse.hand_detector import StableFinder
from fingermouse.motion_cue import shrink, work_factor

#: the side the frames are shrunk to (an integer factor), as the finder's searches
SIDE = 288
#: a pixel moved where the blurred grey differs from the previous call's by
#: more than this many levels and NOISE_FACTOR times the frame's median difference
MIN_DIFF = 8.0
NOISE_FACTOR = 4.0
BLUR_SIGMA = 1.0
#: what moved over the last this many calls' intervals: 2, so a track counts as
#: on nothing only after two doubt checks (30 frames) with nothing moving at it.
#: With 1 (since the previous call only) a wrong track stuck beside the moving
#: hand ended, and the re-find that followed was wrong (clutter_0008, 90
#: frames, 0.671 -> 0.232); with 2 the hand that left is still found on its
#: return in the tuning clips but for camera_0004 (away for 22 frames only)
STILL_CALLS = 2
#: the box around the tracked joints, this many proximal lengths beyond them
MARGIN = 0.75
#: nothing moved at the track: less than this fraction of its box moved
STILL_FRACTION = 0.05
#: a palm anywhere in the frame keeps the track (off: measured on the tuning
#: leave clips, it kept skin_surfaces_0001's track on a still face, whose
#: false palm comes and goes, and re-found it later: 0.817 -> 0.550)
PALM_VETO = False
#: a frame this still since the previous call (fraction moved) keeps the last palm check's answer
MIN_MOVED = 0.002
#: a still track with the key down counts as on nothing only where the palm
#: model finds no palm in the frame (the standard scenes' key-down frames: a
#: palm on 65 of 65 of plain, lighting and mirrored, every 5th frame); off: a
#: track with the key down is never on nothing. Cost: one palm search
#: (13-50 ms) at such a doubt check only, where it is answered
KEY_DOWN_PALM = True
#: a track also counts as on nothing where nothing moved at it since the
#: previous call alone (what moved before it: the hand leaving) and the palm
#: model finds no palm in the frame (False: off). With STILL_CALLS' two
#: calls only, a wrong re-find held on through the hand's leave and after
#: its return (camera_0018 of the scene families, full length: the start
#: checks at 64 and 79 with the hand away, nothing moved at the track since
#: 64 (0.01% of the frame), no palm; the leaving hand moved there before
#: 64). The frame, too, must be still since the previous call (MIN_MOVED),
#: which may be a frame before (a start check beside a doubt check), and the
#: key up: a press held still since the previous call, which had seen it go
#: down, showed the palm model no palm (desk_0015, full length, frame 60:
#: 0.985 -> 0.611 tracked). Cost: one palm search at such a check (session 17)
LEFT_NO_PALM = True


@dataclass(frozen=True, eq=False)
class NoHand:
    """The finder found no finger; ``moved`` (0/1, at the frame shrunk by
    ``factor``) is what moved since its previous call."""

    moved: np.ndarray
    factor: int
    #: the palm model found a palm in the frame (then a hand is there)
    palm: bool = False
    score: float = 0.0
    #: the call's frame shrunk by ``factor`` (BGR), for the palm check of a
    #: still track with the key down
    frame: np.ndarray | None = None
    #: what moved since the previous call alone (0/1; None: not known)
    moved_last: np.ndarray | None = None

    def __bool__(self) -> bool:
        return False

    def moved_at(self, points: np.ndarray, margin: float, last: bool = False) -> float:
        """The fraction of the box around ``points`` (pixels of the frame,
        ``margin`` pixels beyond them) that moved (``last``: since the
        previous call alone, 1.0 if not known)."""
        moved = self.moved_last if last else self.moved
        if moved is None:
            return 1.0
        p = np.asarray(points, float) / self.factor
        m = margin / self.factor
        h, w = moved.shape
        x0, y0 = np.clip(np.floor(p.min(0) - m), 0, [w, h]).astype(int)
        x1, y1 = np.clip(np.ceil(p.max(0) + m) + 1, 0, [w, h]).astype(int)
        box = moved[y0:y1, x0:x1]
        return float(box.mean()) if box.size else 0.0

    def still_at(self, points: np.ndarray, proximal: float, tracker: Any = None) -> bool:
        """Whether nothing moved around the finger at ``points`` (its
        proximal length ``proximal`` px) since the finder's previous calls
        (STILL_CALLS) and no palm was seen in the frame. Where ``tracker``
        (a ``FingerTracker``, if given) last reported the key down, also the
        palm model must find no palm in ``frame`` (KEY_DOWN_PALM; without a
        frame, or off, a track with the key down is never still): a press held
        still is a finger bent where the finder looks for a pointing one (the
        standard scene plain, frame 138: key agreement 0.997 -> 0.973), and
        the palm model sees that hand; a track with the key down on the
        background after the hand has gone would otherwise keep its key down."""
        if self.palm:
            return False
        if self.moved_at(points, MARGIN * proximal) >= STILL_FRACTION:
            # moved over the last calls, but not since the previous one
            # alone, at the track nor (MIN_MOVED) in the frame, and no palm
            # in it, the key up: the hand has gone (LEFT_NO_PALM)
            return (
                LEFT_NO_PALM
                and getattr(tracker, "_reported_key", "up") == "up"
                and self.moved_last is not None
                and float(self.moved_last.mean()) < MIN_MOVED
                and self.moved_at(points, MARGIN * proximal, last=True) < STILL_FRACTION
                and self._no_palm()
            )
        if tracker is None or getattr(tracker, "_reported_key", "up") == "up":
            return True
        return KEY_DOWN_PALM and self._no_palm()

    def _no_palm(self) -> bool:
        """Whether the palm model finds no palm in the call's ``frame`` (False
        without a frame or the model)."""
        if self.frame is None or not hd.available():
            return False
        return not hd.detect_palms(self.frame)


class Stillness:
    """What moved in each frame since the previous one it was given."""

    def __init__(self, side: int = SIDE) -> None:
        self.side = side
        self._last: np.ndarray | None = None
        self._moved: list[np.ndarray] = []

    def __call__(self, frame: np.ndarray) -> NoHand | None:
        """Keep ``frame`` (BGR); a :class:`NoHand` with what moved since the
        previous frame, or None for the first (or a frame of another size)."""
        f = work_factor(frame.shape, self.side)
        grey = cv2.GaussianBlur(
            cv2.cvtColor(shrink(frame, f), cv2.COLOR_BGR2GRAY).astype(np.float32), (0, 0),
            BLUR_SIGMA,
        )  # fmt: skip
        last, self._last = self._last, grey
        if last is None or last.shape != grey.shape:
            self._moved = []
            return None
        diff = cv2.absdiff(grey, last)
        thr = max(MIN_DIFF, NOISE_FACTOR * float(np.median(diff)))
        self._moved = [*self._moved[-(STILL_CALLS - 1) :], diff > thr][-STILL_CALLS:]
        moved = np.logical_or.reduce(self._moved).astype(np.uint8)
        return NoHand(moved, f, moved_last=self._moved[-1].astype(np.uint8))


#: answer a call that finds nothing after a start with a :class:`NoHand`
NO_HAND = True
#: give a start that moved its speed, from this many proximal lengths of
#: motion since the previous call (0: off). At 0.1 it never fired on
#: skin_surfaces_0005 (4-7 px a frame on a proximal length of 97 px); at 0.05
#: that clip's tracker seed 1 went from 0.096 to 0.836 (90 frames)
START_SPEED = 0.05
#: and up to this many (more: the previous call was not the frame before, as in a
#: service's search on the newest frames, or the finger too fast to catch up)
START_SPEED_MAX = 0.6
#: at start-up two detections of the same finger agree also when it turned
#: between them by at most this many degrees (0: off): the shapes are compared
#: after the best rotation about their centres, since a centred comparison
#: takes a turning finger's ends for a change of shape (skin_surfaces_0006, 90
#: frames: right on frames 6 and 8, 0.03 L from the truth, 0.17 L apart
#: centred, 0.01 L once turned by 8 degrees; the start came at 82)
TURN_DEG = 20.0
#: and the fallback's detections agree also with one of the last this many
#: calls' (1: off, as hand_detector.FALLBACK_GAP). At 4, with the turn, the
#: 90-frame skin_surfaces tuning cuts gained (0.644 -> 0.689: _0006 0.089 ->
#: 0.911), but the full-length skin_surfaces_0015 started on a wrong finger
#: at frame 51 (0.466 -> 0.000) that held its key down while the hand was out
#: of view (39 frames); session 13's clutter_0012 lost the same way
FALLBACK_GAP = 1
#: before a start, a fallback detection found by its motion is measured against
#: the palm the palm model finds near it (on this call's frame or the one
#: before; the learned detector is asked on every call while it sees a palm):
#: a finger (mcp -> tip) shorter than this many palm-box sides is refused (0:
#: off). The motion search's wrong answers are mostly a finger bent in a press
#: read short or backwards (its proximal or middle phalanx): on the desk and
#: skin_surfaces tuning seeds (frames 0-59, every confident motion answer
#: with a palm near, the palm model asked on each frame) right ones were
#: 0.81-9.1 boxes long (median 1.51; none under 0.8), wrong ones 0.17-1.27
#: (median 0.50; 114 of 169 under 0.65). Real hands' palm boxes are larger
#: beside their fingers: on the real open hand (hand_landmarker_test_video)
#: the motion answers of frames 17-22 are 0.70-0.83 boxes long, and at 1.2
#: its seed-0 start moved from 18 to 75 and pressed (key down 0.000 -> 0.119)
PALM_SCALE = 0.65
#: a palm is near when a keypoint of it lies within this many box sides of a
#: joint (right motion answers: 1.1 at most); with PALM_AWAY, where palms
#: were found and none is near, the motion answer is refused as well. Off: it
#: refused a stub at the frame's edge while the palm model saw the other hand
#: (skin_surfaces_0015), but also skin_surfaces_0013's right start at 21,
#: where the palm model found a palm elsewhere only (90 frames, 0.278 -> 0.067)
PALM_NEAR = 1.5
PALM_AWAY = False
#: and a motion answer at least PALM_BAR_SCALE palm boxes long (2 of 169
#: wrong ones, 113 of 115 right ones above) starts from the finder's bar
#: (0.6), not the motion search's start bar (autoinit.MOTION_START_SCORE
#: 0.75), which is there for the short reads of a press (False: off;
#: skin_surfaces_0017, 90 frames: a right start at 7, not 17, 0.811 -> 0.922)
PALM_SCALE_BAR = True
PALM_BAR_SCALE = 1.2
#: but not a "finger" longer than this many of its widths (0: no limit): right
#: motion answers are 4-8.5 widths long (real fingers 2.6-5.3); without it
#: skin_surfaces_0006 started on a thin wrong one 11 widths long at 0.62
#: (90 frames, 0.089 -> 0.000)
PALM_BAR_SLENDER = 9.0
#: Lucas-Kanade for a start's motion, as the tracker's re-find
LK = {"winSize": (21, 21), "maxLevel": 3,
      "criteria": (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)}  # fmt: skip


class WatchingFinder(StableFinder):
    """:class:`fingermouse.hand_detector.StableFinder` that also watches its
    frames: after a start, a call that finds nothing answers a :class:`NoHand`
    (``no_hand``); a start that moved since the previous call is placed on
    that call's frame, so the tracker learns there and comes in with the
    finger's speed (``start_speed`` proximal lengths of motion or more; 0 off);
    before a start, detections of a finger that turned by up to ``turn_deg``
    agree (0 off), and the fallback's ``fallback_gap`` calls apart.
    Other arguments: :class:`~fingermouse.hand_detector.StableFinder`'s."""

    def __init__(
        self, *args: Any, no_hand: bool | None = None, start_speed: float | None = None,
        turn_deg: float | None = None, **kwargs: Any,
    ) -> None:  # fmt: skip
        kwargs.setdefault("fallback_gap", FALLBACK_GAP)
        super().__init__(*args, **kwargs)
        self.no_hand = NO_HAND if no_hand is None else bool(no_hand)
        self.start_speed = START_SPEED if start_speed is None else float(start_speed)
        self.turn_deg = TURN_DEG if turn_deg is None else float(turn_deg)
        self._stillness = Stillness()
        self._previous: np.ndarray | None = None
        #: whether the last palm check found a palm (None: none yet)
        self._palm: bool | None = None

    def __call__(self, frame: np.ndarray) -> Any:
        was_started, last = self.started, self._last
        found = super().__call__(frame)
        nothing = self._stillness(frame)
        if not was_started:
            if found is not None and self.started and self._start is None:
                if not self._learned_pair(found, last):
                    self._moving_start(frame, found)
            self._previous = None if self.started else frame.copy()
        if found is None and self.started and self.no_hand and nothing is not None:
            small = shrink(frame, nothing.factor)
            small = small.copy() if small is frame else small
            return replace(nothing, palm=self._palm_in(frame, nothing), frame=small)
        return found

    def _fall_back(self, frame: np.ndarray) -> Any:
        """:meth:`StableFinder._fall_back`, the model-based answers found by
        their motion checked against the palm before a start
        (:meth:`_palm_checked`)."""
        model = self.fallback
        if self.started or model is None or PALM_SCALE <= 0 or not hasattr(model, "found"):
            return super()._fall_back(frame)
        self.fallback = lambda f: self._palm_checked(model, f)
        try:
            return super()._fall_back(frame)
        finally:
            self.fallback = model

    def _palm_checked(self, model: Any, frame: np.ndarray) -> Any:
        """``model``'s answer on ``frame`` (a :class:`~fingermouse.autoinit.ModelFinder`),
        where the palm model found palms on this frame or the one before: its
        detection found by motion refused when it is shorter than PALM_SCALE
        boxes of the palm near it (or no palm is near, PALM_AWAY), and given at
        the finder's bar (PALM_SCALE_BAR) from PALM_BAR_SCALE boxes on."""
        answer = model(frame)
        found = model.found
        if found is None or "outline" not in found.cues:
            return answer
        call, palms = self._palms
        if self._calls - call > 1 or not palms:
            return answer  # no palm seen on this frame or the one before
        palm = self._near_palm(np.asarray(found.points, float), palms)
        if palm is None:
            return None if PALM_AWAY else answer
        side = float(max(palm.box[2], palm.box[3]))
        if found.length < PALM_SCALE * side:
            return None  # a bent finger read short or backwards
        slender = PALM_BAR_SLENDER > 0 and found.length > PALM_BAR_SLENDER * found.width
        lower = PALM_SCALE_BAR and found.length >= PALM_BAR_SCALE * side and not slender
        if lower and found.score >= self.min_score:
            return found
        return answer

    @staticmethod
    def _near_palm(points: np.ndarray, palms: list) -> Any:
        """Of ``palms``, the one nearest ``points`` within PALM_NEAR box sides
        of a joint, or None."""
        best, best_d = None, np.inf
        for palm in palms:
            side = float(max(palm.box[2], palm.box[3]))
            d = float(np.min(np.linalg.norm(palm.keypoints[None] - points[:, None], axis=2)))
            if d <= PALM_NEAR * side and d < best_d:
                best, best_d = palm, d
        return best

    def _agree(
        self, points: np.ndarray, last: np.ndarray, moving: bool = False, shift: float = 0.0
    ) -> bool:
        """:meth:`StableFinder._agree`, or the same shape once turned by at most
        ``turn_deg`` between the two (the centres moved as that allows)."""
        agreed = super()._agree(points, last, moving, shift)
        if agreed or self.turn_deg <= 0:
            return agreed
        p, q = np.asarray(points, float), np.asarray(last, float)
        length = float(np.linalg.norm(p[1] - p[0]))
        pc, qc = p - p.mean(0), q - q.mean(0)
        turn = np.arctan2(np.sum(qc[:, 0] * pc[:, 1] - qc[:, 1] * pc[:, 0]), np.sum(qc * pc))
        if abs(np.degrees(turn)) > self.turn_deg:
            return False
        c, s = np.cos(turn), np.sin(turn)
        turned = qc @ np.array([[c, s], [-s, c]])
        same = np.all(np.linalg.norm(pc - turned, axis=1) <= self.agree * length)
        allowed = shift or (self.agree_shift if moving else self.still_shift)
        return bool(same and np.linalg.norm(p.mean(0) - q.mean(0)) <= allowed * length)

    def _palm_in(self, frame: np.ndarray, nothing: NoHand) -> bool:
        """Whether the palm model finds a palm in ``frame``: this call's
        learned detector's answer if it was asked; no palm if the last check
        found none and the frame is still since (less than MIN_MOVED of it
        moved: the hand away, the finder asked on every frame while lost);
        else the palm model's (a palm is not kept: on a still face the model
        fires on some frames only, skin_surfaces_0001)."""
        if not PALM_VETO or self.learned is False:
            return False
        if self._since_learned == 0:  # (asked on this call)
            palm = self._palm_seen
        elif self._palm is False and float(nothing.moved.mean()) < MIN_MOVED:
            palm = False
        else:
            palm = bool(hd.detect_palms(frame))
        self._palm = palm
        return palm

    def _learned_pair(self, found: Any, last: Any) -> bool:
        """Whether the start ``found`` is a learned detection agreeing joint by
        joint with the previous call's (``agree``): MediaPipe's landmarks on
        consecutive frames, as on the real clips, where a start placed on the
        frame before lost the track (cam0_test 0.923 -> 0.872, cam1_test 0.990
        -> 0.979); those start as they did."""
        if getattr(found, "hand", None) is None or last is None:
            return False
        p, q = np.asarray(found.points, float), np.asarray(last.points, float)
        length = float(np.linalg.norm(p[1] - p[0]))
        return bool(np.all(np.linalg.norm(p - q, axis=1) <= self.agree * length))

    def _moving_start(self, frame: np.ndarray, found: Any) -> None:
        """Place the start ``found`` on the previous call's frame when the
        finger moved since by ``start_speed`` to START_SPEED_MAX proximal
        lengths (the median of its joints' Lucas-Kanade motion from here back)."""
        before = self._previous
        if self.start_speed <= 0 or before is None or before.shape != frame.shape:
            return
        if not is_dataclass(found):  # (a detection's points cannot be moved)
            return
        p = np.asarray(found.points, float)
        now = p.astype(np.float32)[:, None, :]
        grey = [cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in (frame, before)]
        back, status, _ = cv2.calcOpticalFlowPyrLK(grey[0], grey[1], now, None, **LK)
        good = status[:, 0] == 1
        if good.sum() < 2:
            return
        moved = np.median((now - back)[good, 0, :].astype(float), axis=0)
        shift = float(np.hypot(*moved)) / float(np.linalg.norm(p[1] - p[0]))
        if not self.start_speed <= shift <= START_SPEED_MAX:
            return
        self._start = (before, replace(found, points=p - moved), found)


__all__ = ["NoHand", "Stillness", "WatchingFinder"]
