"""Re-finding a lost limb by a wide search over its two joint angles.

The inference (SV-MAP, MFMC or MiCT) explores a few process-noise standard
deviations around last frame's estimate. A far arm hidden behind the torso
is held by its potentials and dynamics only; when its forearm swings out
from behind the body, 30 px from where the estimate drifted, no sample goes
there and the limb is lost for good (docs/body_tracking.md, "Re-finding").
After each inference step, :func:`refind_chains` looks at every two-part
limb (upper arm + forearm, thigh + shank) hanging from the torso: with the
proximal joint where the torso's estimate puts it and the parts' lengths of
their estimates, it scores a grid of (upper angle, bend) configurations

    score = log phi_upper + log phi_lower

(the parts' own likelihoods, with a depth map of the other parts'
estimates), refines the best one on a finer grid, and when the best beats
the current estimate's score by ``margin`` the limb's estimate (and the
rest of the chain below it, moved rigidly) is replaced. Bends are limited to
the way an elbow or a knee bends (the tracker's facing direction). Only a
lost limb is searched (its lower part scores under ``min_evidence`` above a
wholly hidden part), and a candidate must be seen there and match in colour.
:func:`refind_torso` does the same for the torso (rotations about the neck
and shifts) when its likelihood fell well below its first frame's. The same
search runs after each method's step, so the three methods still share one
network, one likelihood and one sample budget.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from walker.body_tracking.model import BodyModel, apply_state, joint_map

__all__ = [
    "RefindParams",
    "Chain",
    "limb_chains",
    "chain_states",
    "refind_chain",
    "refind_torso",
    "coupled_states",
    "is_coupled",
]


@dataclass(frozen=True)
class RefindParams:
    """Grid and acceptance of the limb search (angles in degrees)."""

    upper_step: float = 15.0  # grid of the upper part's hang angle (full circle)
    #: a candidate's score includes the parts carried with its lower part
    #: (hand, foot) where the candidate puts them: the search then weighs
    #: every part it moves, and its work grows with the parts of the chain
    score_descendants: bool = True
    bend_step: float = 10.0
    elbow_range: tuple[float, float] = (0.0, 140.0)  # elbow flexion (forearm forward)
    knee_range: tuple[float, float] = (0.0, 140.0)  # knee flexion (shank back)
    refine: int = 2  # refinement grid: 2 r + 1 values per angle at half the step
    margin: float = 1.5  # log-likelihood gain needed to replace the estimate
    #: a wide prior on the change of each of the two angles from the current
    #: estimate (deg): - (d_upper^2 + d_lower^2) / 2 sigma^2 joins the score
    angle_sigma: float = 45.0
    #: a far limb's prior is also centred on its near partner's two angles
    #: (the nearer centre counts): both arms swung overhead together
    #: (jumping jacks) put the far forearm 150-180 deg from a far arm left
    #: hanging, a prior of 12-15 against a gain of 4-8 (session 13, seed 12
    #: of ``long_static_cluttered``); False: its own estimate's angles only
    partner_prior: bool = True
    #: ... only while the partner's upper part is raised at least this much
    #: from straight down in the image (deg; a walk's arm swing stays within
    #: about 40); None: always
    partner_raise: float | None = 60.0
    #: a candidate's lower part must score this much above a wholly hidden
    #: part (log phi with every point occluded): the search moves a limb to
    #: where the image shows it, never into hiding
    min_evidence: float = 2.0
    #: search a limb only while its lower part is lost (scores under that
    #: evidence level where it is now); False: every frame
    only_lost: bool = True
    #: also search a limb whose lower part scores this much below a well-seen
    #: one's (the better first-frame log phi of that part and of the other
    #: side's): a limb partly on clutter is not "lost" by the rule above but
    #: may still be in the wrong place; None: only the rule above
    weak_drop: float | None = 3.0
    #: the upper part's hang angle searched only within +-this of straight
    #: down (deg; the capture of a walk: arms and thighs swing within about
    #: 40 deg); None: the full circle
    hang_limit: float | None = None
    #: the upper part's angle against its parent (the torso) held within a
    #: joint's range of motion (deg, the walker's conventions: positive
    #: forward), per limb kind: (("arm", lo, hi), ("leg", lo, hi)); the
    #: shoulder's and hip's flexion / extension, the usual clinical ranges
    #: (session 12: on a cluttered scene the search had raised a far arm 165
    #: deg backwards and a far thigh 120-130 deg forwards, onto the
    #: background's colours); () : none
    joint_ranges: tuple[tuple[str, float, float], ...] = (
        ("arm", -60.0, 180.0),
        ("leg", -30.0, 120.0),
    )
    #: the torso's search: rotations about the neck (deg) and shifts (px at
    #: a body of 200 px) on a grid; the gain it needs (its cue weighs 3)
    torso_rotation: float = 20.0
    torso_rotation_step: float = 4.0
    torso_shift: float = 8.0
    torso_shift_step: float = 4.0
    torso_margin: float = 3.0
    #: the torso's grid searched coarse to fine: every this-th value of each
    #: axis (rotation, x and y shift) from the middle one, then the full
    #: grid's neighbours of the best (72 of 275 candidates); 1: the full grid
    torso_coarse: int = 2
    #: search the torso only when its log phi fell this much below its first
    #: frame's
    torso_drop: float = 6.0
    #: and (the tracker's rule, session 12) only when it also fell this much
    #: below its running level, an exponential average (weight
    #: ``torso_level_rate`` per frame) of its log phi at the frames' estimates:
    #: the first frame's level is passed in most frames (an arm across the
    #: torso), a real drop is a fall against the recent frames; None: the
    #: first frame's rule alone
    torso_level_drop: float | None = 0.5
    torso_level_rate: float = 0.1
    #: when the torso is replaced, a limb hanging from it keeps its elbow /
    #: knee and is re-aimed from its new shoulder / hip (the rest of the limb
    #: stays); False: the whole limb is shifted by its joint's move
    torso_reaim: bool = True
    #: a torso candidate's score includes the change of the scores of the
    #: parts hanging from it (head, upper arms, thighs) where it puts them
    torso_children: bool = True
    #: also search a limb at its first-frame lengths when these differ from
    #: the torso-scaled ones by more than this fraction (the torso's length
    #: is the least certain of the scales: its hip end slides along the
    #: thighs); None: the torso-scaled lengths only
    first_lengths: float | None = 0.03
    #: when the torso's search keeps the torso, its best this many candidates
    #: by the torso's own score (that beat the estimate's by
    #: ``torso_margin``) are scored again with the legs re-found from their
    #: new hips by their own grid (the tracker's ``_torso_with_legs``): a
    #: torso tilted with a drifted thigh is held by that thigh when the
    #: thigh is only re-aimed (session 13, seed 12); 0: off
    torso_refind_children: int = 3
    #: coupled motion (session 15): a far limb whose two hang angles were
    #: within this of its near partner's at the last frame's estimates (deg),
    #: while that partner was raised ``partner_raise`` from straight down and
    #: swinging (``couple_speed``), or the two were coupled the frame before
    #: and that was at most ``couple_hold`` frames ago, is *coupled*: it is first put
    #: where the partner's change of angles since the last frame takes it
    #: (:func:`coupled_states`), and its search must then beat that by
    #: ``couple_margin``. Jumping jacks swing both arms together; the far
    #: forearm a few degrees under the near one is hidden behind it, and a
    #: hidden arm scores below one put on the background's colours (session
    #: 14, seed 12 of ``long_static_cluttered``); None: off
    couple_within: float | None = 20.0
    #: the partner's upper part swings at least this much a frame (deg) for
    #: a coupling to start (an arm held up does not couple its partner)
    couple_speed: float = 3.0
    couple_hold: int = 20
    #: the coupled position is taken when it scores at least the step's
    #: estimate's log phi (the chain's parts) minus this
    couple_tolerance: float = 1.0
    #: a coupled limb's search: the gain it needs (instead of ``margin``) and
    #: its angle prior's sigma (deg, instead of ``angle_sigma``), centred on
    #: the coupled position: the background above the head can hold a far
    #: arm 60-80 deg from a hidden one 6-8 better in log phi (seed 12's jacks)
    couple_margin: float = 1.5
    couple_sigma: float = 15.0
    #: search a coupled limb at all (False: it follows its partner until
    #: the step's estimate beats the coupled position by ``couple_tolerance``)
    couple_search: bool = True


@dataclass(frozen=True)
class Chain:
    """A limb: ``upper`` and ``lower`` part indices, the ``parent`` part
    holding the proximal joint ``joint``, the lower part's ``descendants``
    (hand, foot; moved rigidly with it) and the bend's sign convention."""

    parent: int
    upper: int
    lower: int
    joint: str
    descendants: tuple[int, ...]
    kind: str  # "arm" or "leg"


def limb_chains(model: BodyModel) -> list[Chain]:
    """The arms and legs of ``model``, near limbs first (a far limb's search
    then sees the near limbs where they have just been put)."""
    out = []
    for side in ("near", "far"):
        for kind, up, lo in (("arm", "upper_arm", "forearm"), ("leg", "thigh", "shank")):
            u, lo_name = f"{up}_{side}", f"{lo}_{side}"
            if u not in model.index or lo_name not in model.index:
                continue
            spec = model.specs[model.index[u]]
            assert spec.parent is not None and spec.joint is not None
            lo_i = model.index[lo_name]
            desc = tuple(
                i
                for i, s in enumerate(model.specs)
                if s.parent is not None and _descends(model, i, lo_i)
            )
            out.append(
                Chain(model.index[spec.parent], model.index[u], lo_i, spec.joint, desc, kind)
            )
    return out


def _descends(model: BodyModel, i: int, ancestor: int) -> bool:
    s = model.specs[i]
    while s.parent is not None:
        p = model.index[s.parent]
        if p == ancestor:
            return True
        s = model.specs[p]
    return False


def _segment_states(
    start: NDArray[np.float64], hang: NDArray[np.float64], length: float, sgn: int
) -> NDArray[np.float64]:
    """Similarity states (K, 6) of parts from ``start`` (K, 2) at hang angles
    ``hang`` (K,) rad (0: straight down, positive forward) of ``length``."""
    dx = sgn * np.sin(hang) * length
    dy = np.cos(hang) * length
    return np.stack([dx, -dy, dy, dx, start[:, 0], start[:, 1]], axis=1)


def chain_states(
    joint: NDArray[np.float64],
    hang_upper: NDArray[np.float64],
    bend: NDArray[np.float64],
    lengths: tuple[float, float],
    sgn: int,
    kind: str,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """States (K, 6) of the upper and lower part for K configurations: the
    upper part hangs from ``joint`` at ``hang_upper`` (rad), the lower one
    from the upper's end, bent by ``bend`` (rad, the walker's flexion: an
    elbow bends the forearm forward, a knee the shank back)."""
    k = hang_upper.shape[0]
    up = _segment_states(np.broadcast_to(joint, (k, 2)), hang_upper, lengths[0], sgn)
    hang_lower = hang_upper + bend if kind == "arm" else hang_upper - bend
    lo = _segment_states(up[:, 4:6] + up[:, [0, 2]], hang_lower, lengths[1], sgn)
    return up, lo


def _hang(state: NDArray[np.float64], sgn: int) -> float:
    return float(np.arctan2(sgn * state[0], state[2]))


def _wrap(a: NDArray[np.float64]) -> NDArray[np.float64]:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _rigid(
    old: NDArray[np.float64], new: NDArray[np.float64], x: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``x`` moved by the similarity taking state ``old`` to state ``new``."""
    mo = np.array([[old[0], old[1]], [old[2], old[3]]])
    mn = np.array([[new[0], new[1]], [new[2], new[3]]])
    r = mn @ np.linalg.inv(mo)
    mx = r @ np.array([[x[0], x[1]], [x[2], x[3]]])
    t = r @ (x[4:6] - old[4:6]) + new[4:6]
    return np.array([mx[0, 0], mx[0, 1], mx[1, 0], mx[1, 1], t[0], t[1]])


def _rigid_many(
    old: NDArray[np.float64], new: NDArray[np.float64], x: NDArray[np.float64]
) -> NDArray[np.float64]:
    """:func:`_rigid` for K new states ``new`` (K, 6) at once -> (K, 6)."""
    mo = np.array([[old[0], old[1]], [old[2], old[3]]])
    r = new[:, :4].reshape(-1, 2, 2) @ np.linalg.inv(mo)
    out = np.empty((len(new), 6))
    out[:, :4] = (r @ x[:4].reshape(2, 2)).reshape(-1, 4)
    out[:, 4:6] = r @ (x[4:6] - old[4:6]) + new[:, 4:6]
    return out


#: ``grid(hang, bend, lengths, joint, angles, inv2, floor, parts, states)``
#: (``angles`` (m, 2): the prior's centres, (hang_upper, hang_lower) each):
#: the best (score, hang, bend) of a limb's grid (the
#: search's ``best_of``; ``parts`` the upper, lower and carried part
#: indices, carried from their ``states``), as ``_kernels.chain_grid_best``
GridSearch = Callable[..., tuple[float, float, float]]


def refind_chain(
    model: BodyModel,
    chain: Chain,
    states: NDArray[np.float64],
    score: Callable[[int, NDArray[np.float64]], NDArray[np.float64]],
    params: RefindParams,
    hidden: Sequence[float] | NDArray[np.float64] | None = None,
    looks: Callable[[int, NDArray[np.float64]], NDArray[np.float64]] | None = None,
    lengths: tuple[float, float] | Sequence[tuple[float, float]] | None = None,
    reference: float | None = None,
    stats: dict[str, int] | None = None,
    terms: Callable[[int, NDArray[np.float64]], tuple[NDArray[np.float64], NDArray[np.float64]]]
    | None = None,
    grid: GridSearch | None = None,
    partner: Chain | None = None,
) -> tuple[NDArray[np.float64] | None, float]:
    """Search ``chain``'s configurations around the parent's joint point.

    ``score(i, X)`` is part i's log-likelihood at states X (K, 6) (with a
    depth map of the other parts); ``hidden[i]`` part i's log phi when
    every point of it is occluded. Only configurations whose lower part
    scores ``params.min_evidence`` above that compete (default: all), and
    with ``looks(i, X)`` (the appearance term alone, relative to a wholly
    hidden part's) only those where it is >= 0: the part's colours match
    better than a hidden part is assumed to (a strong edge of the background
    alone does not make a limb). ``lengths`` (upper, lower) are the parts'
    lengths of the candidates (default: those of their estimates);
    several (upper, lower) pairs: the grid is searched at each;
    ``reference`` the log phi of a well-seen lower part (with
    ``params.weak_drop``, a limb scoring that much below it is searched too).
    ``stats["limb_searches"]`` counts the searches made (limbs not left
    alone by the lost / weak rule). ``terms(i, X)``, when given, is
    ``(score(i, X), looks(i, X))`` from one pass over the points (the lower
    part's candidates are then scored once). The upper part is scored once
    per hang angle, and a hand or foot carried along only where the lower
    part passed the gates. ``grid``, when given, scores each grid in one
    call (:data:`GridSearch`; the tracker's is the numba kernel
    ``_kernels.chain_grid_best``) instead of ``score`` / ``terms`` / ``looks``.
    ``partner`` (the other side's limb of the same kind): the angle prior's
    second centre while it is raised (:func:`_prior_centres`).
    Returns (the new states of every part, the gain)
    when the best configuration beats the current estimate by
    ``params.margin``, else (None, gain).
    """
    sgn = model.direction
    tmpl = model.templates[chain.parent]
    joint = apply_state(states[chain.parent], np.asarray(tmpl.joints[chain.joint]))
    if lengths is None:
        lengths = (
            float(np.hypot(states[chain.upper, 0], states[chain.upper, 2])),
            float(np.hypot(states[chain.lower, 0], states[chain.lower, 2])),
        )
    options = [lengths] if np.ndim(lengths) == 1 else list(lengths)
    lo_rng = params.elbow_range if chain.kind == "arm" else params.knee_range
    s_lower = score(chain.lower, states[chain.lower][None])
    current = float(score(chain.upper, states[chain.upper][None])[0] + s_lower[0])
    below = chain.descendants if params.score_descendants else ()
    if hidden is not None and params.only_lost:
        lo_now = float(s_lower[0])
        weak = (
            params.weak_drop is not None
            and reference is not None
            and lo_now < reference - params.weak_drop
        )
        if lo_now >= hidden[chain.lower] + params.min_evidence and not weak:
            return None, 0.0  # the lower part is seen where it is: not lost
    if stats is not None:
        stats["limb_searches"] = stats.get("limb_searches", 0) + 1
    angles = _prior_centres(states, chain, partner, sgn, params)
    inv2 = 0.5 / np.radians(params.angle_sigma) ** 2

    floor = -np.inf if hidden is None else float(hidden[chain.lower]) + params.min_evidence

    def best_of(
        hang: NDArray[np.float64], bend: NDArray[np.float64], lengths: tuple[float, float]
    ) -> tuple[float, float, float]:
        if grid is not None:
            parts = (chain.upper, chain.lower, *below)
            return grid(hang, bend, lengths, joint, angles, inv2, floor, parts, states)
        hh, bb = np.meshgrid(hang, bend, indexing="ij")
        up, lo = chain_states(joint, hh.ravel(), bb.ravel(), lengths, sgn, chain.kind)
        if terms is not None:
            s_lo, look = terms(chain.lower, lo)
        else:
            s_lo = score(chain.lower, lo)
            look = None if looks is None else looks(chain.lower, lo)
        ok = np.isfinite(s_lo) & (s_lo >= floor)
        if look is not None:
            ok &= look >= 0.0
        if not ok.any():
            return -np.inf, float(hh.ravel()[0]), float(bb.ravel()[0])
        # the upper part's score depends on its angle only
        s_up = score(chain.upper, up[:: bend.size])
        hl = hh + bb if chain.kind == "arm" else hh - bb
        hu, hv = hh.ravel()[None], hl.ravel()[None]
        d2 = _wrap(hu - angles[:, :1]) ** 2 + _wrap(hv - angles[:, 1:]) ** 2
        prior = inv2 * np.min(d2, axis=0)
        total = np.repeat(s_up, bend.size) + s_lo - prior
        if below:  # a hand or foot, carried rigidly with the lower part
            idx = np.flatnonzero(ok)
            for d in below:
                total[idx] += score(d, _rigid_many(states[chain.lower], lo[idx], states[d]))
        total = np.where(ok & np.isfinite(total), total, -np.inf)
        k = int(np.argmax(total))
        return float(total[k]), float(hh.ravel()[k]), float(bb.ravel()[k])

    step_u, step_b = np.radians(params.upper_step), np.radians(params.bend_step)
    hang = np.arange(0.0, 2 * np.pi, step_u) - np.pi
    lim = np.pi if params.hang_limit is None else np.radians(params.hang_limit)
    hang = hang[np.abs(hang) <= lim + 1e-9]
    rng = dict((k, (a, b)) for k, a, b in params.joint_ranges).get(chain.kind)
    if rng is not None:
        p = states[chain.parent]
        lean = float(np.arctan2(sgn * p[0], -p[2]))  # the parent's lean (model.angles_deg)

        def allowed(h: NDArray[np.float64]) -> NDArray[np.float64]:
            rel = np.degrees(_wrap(h + lean))
            return h[(rel >= rng[0] - 1e-9) & (rel <= rng[1] + 1e-9)]

        hang = allowed(hang)
    bend = np.radians(np.arange(lo_rng[0], lo_rng[1] + 1e-9, params.bend_step))
    if below:  # the gain is against the whole chain's current score
        current += sum(float(score(d, states[d][None])[0]) for d in below)
    found = []
    for ln in options:
        if not hang.size:
            break
        best, h0, b0 = best_of(hang, bend, ln)
        if params.refine > 0:
            r = np.arange(-params.refine, params.refine + 1) / (2.0 * params.refine)
            b_lo, b_hi = np.radians(lo_rng[0]), np.radians(lo_rng[1])
            fine = np.clip(h0 + r * step_u, -lim, lim)
            if rng is not None:
                fine = allowed(fine)
            if fine.size:
                best, h0, b0 = best_of(fine, np.clip(b0 + r * step_b, b_lo, b_hi), ln)
        found.append((best, h0, b0, ln))
    if not found:  # no hang angle in the joint's range
        return None, -np.inf
    best, h0, b0, ln = max(found, key=lambda f: f[0])
    gain = best - current
    if not (np.isfinite(best) and gain > params.margin):
        return None, gain
    up, lo = chain_states(joint, np.array([h0]), np.array([b0]), ln, sgn, chain.kind)
    out = np.array(states, dtype=float, copy=True)
    for i in chain.descendants:
        out[i] = _rigid(states[chain.lower], lo[0], states[i])
    out[chain.upper], out[chain.lower] = up[0], lo[0]
    return out, gain


def _prior_centres(
    states: NDArray[np.float64],
    chain: Chain,
    partner: Chain | None,
    sgn: int,
    params: RefindParams,
) -> NDArray[np.float64]:
    """The angle prior's centres (m, 2), (upper, lower) hang angles (rad):
    the limb's estimate, and its ``partner``'s (``params.partner_prior``)
    while that one's upper part is raised ``params.partner_raise`` from
    straight down."""
    out = [(_hang(states[chain.upper], sgn), _hang(states[chain.lower], sgn))]
    if partner is not None and params.partner_prior:
        h = _hang(states[partner.upper], sgn)
        lim = params.partner_raise
        if lim is None or abs(np.degrees(h)) >= lim:
            out.append((h, _hang(states[partner.lower], sgn)))
    return np.array(out)


def _hang_pair(states: NDArray[np.float64], chain: Chain, sgn: int) -> NDArray[np.float64]:
    return np.array([_hang(states[chain.upper], sgn), _hang(states[chain.lower], sgn)])


def is_coupled(
    states: NDArray[np.float64], chain: Chain, partner: Chain, sgn: int, within: float
) -> bool:
    """Whether ``chain``'s two hang angles lie within ``within`` deg of its
    ``partner``'s at ``states``."""
    d = _wrap(_hang_pair(states, chain, sgn) - _hang_pair(states, partner, sgn))
    return bool(np.all(np.abs(np.degrees(d)) <= within))


def coupled_states(
    model: BodyModel,
    chain: Chain,
    partner: Chain,
    states: NDArray[np.float64],
    previous: NDArray[np.float64],
) -> NDArray[np.float64]:
    """``states`` with ``chain`` (and the parts below it, moved rigidly) at
    its hang angles of ``previous`` (the last frame's estimates) changed by
    as much as its ``partner``'s changed from ``previous`` to ``states``;
    the chain hangs from its joint point on the parent at ``states``, its
    parts keep their lengths there."""
    sgn = model.direction
    change = _wrap(_hang_pair(states, partner, sgn) - _hang_pair(previous, partner, sgn))
    hu, hl = _hang_pair(previous, chain, sgn) + change
    bend = hl - hu if chain.kind == "arm" else hu - hl
    tmpl = model.templates[chain.parent]
    joint = apply_state(states[chain.parent], np.asarray(tmpl.joints[chain.joint]))
    lengths = (
        float(np.hypot(states[chain.upper, 0], states[chain.upper, 2])),
        float(np.hypot(states[chain.lower, 0], states[chain.lower, 2])),
    )
    up, lo = chain_states(joint, np.array([hu]), np.array([bend]), lengths, sgn, chain.kind)
    out = np.array(states, dtype=float, copy=True)
    for i in chain.descendants:
        out[i] = _rigid(states[chain.lower], lo[0], states[i])
    out[chain.upper], out[chain.lower] = up[0], lo[0]
    return out


def refind_torso(
    model: BodyModel,
    states: NDArray[np.float64],
    score: Callable[[int, NDArray[np.float64]], NDArray[np.float64]],
    params: RefindParams,
    scale: float = 1.0,
    first: float | None = None,
    level: float | None = None,
    stats: dict[str, int] | None = None,
    keep: list[tuple[float, NDArray[np.float64], dict[int, NDArray[np.float64]]]] | None = None,
) -> tuple[NDArray[np.float64] | None, float]:
    """Search the torso's rotations about its neck end and its shifts on a
    grid (``params.torso_*``, shifts times ``scale``); when the best beats
    the current estimate by ``params.torso_margin``, the torso is replaced
    and every part hanging from it (head, limbs) is moved with its joint
    point (:func:`_torso_children`); with ``params.torso_children`` a
    candidate's score includes what that move does to those parts' scores.
    With
    ``first`` (the torso's log phi in the first frame) it searches only when
    the torso scores ``params.torso_drop`` below that, and with ``level``
    (its running level, :class:`RefindParams`) only when it also scores
    ``params.torso_level_drop`` below that; ``stats["torso_searches"]``
    counts the searches made. ``keep``, when given, gets the best
    ``params.torso_refind_children`` candidates by the torso's own score
    that beat the estimate's by ``params.torso_margin``, as (that gain, the
    torso's state, the parts moved with it) when the search keeps the
    torso. Returns (new states, gain) or (None, gain)."""
    i = model.index["torso"]
    x = states[i]
    current = float(score(i, x[None])[0])
    if first is not None and current >= first - params.torso_drop:
        return None, 0.0
    if level is not None and params.torso_level_drop is not None:
        if current >= level - params.torso_level_drop:
            return None, 0.0
    if stats is not None:
        stats["torso_searches"] = stats.get("torso_searches", 0) + 1
    rot = np.radians(
        np.arange(-params.torso_rotation, params.torso_rotation + 1e-9, params.torso_rotation_step)
    )
    sh = scale * np.arange(-params.torso_shift, params.torso_shift + 1e-9, params.torso_shift_step)
    f = max(int(params.torso_coarse), 1)
    # the coarse grid: every f-th value of each axis, counted from the middle one
    axes = [np.arange(rot.size)] + [
        np.flatnonzero((np.arange(v.size) - v.size // 2) % f == 0) for v in (sh, sh)
    ]
    n_keep = params.torso_refind_children if keep is not None else 0
    own: list[tuple[float, NDArray[np.float64], dict[int, NDArray[np.float64]]]] = []
    found = [_torso_grid(model, states, score, params, rot, sh, axes, n_keep, own)]
    if f > 1:  # the full grid's neighbours of the coarse best
        best = found[0][3]
        axes = [
            np.arange(max(b - 1, 0), min(b + 2, v.size))
            for b, v in zip(best, (rot, sh, sh), strict=True)
        ]
        found.append(_torso_grid(model, states, score, params, rot, sh, axes, n_keep, own))
    ll_best, cand, moved, _ = max(found, key=lambda r: r[0])
    gain = ll_best - current
    if not gain > params.torso_margin:
        if keep is not None:
            own.sort(key=lambda r: -r[0])
            for g, c, m in own:
                if len(keep) >= n_keep or g - current <= params.torso_margin:
                    break
                if not any(np.array_equal(c, k[1]) for k in keep):
                    keep.append((g - current, c, m))
        return None, gain
    out = np.array(states, dtype=float, copy=True)
    out[i] = cand
    for j, xs in moved.items():
        out[j] = xs
    return out, gain


def _torso_grid(
    model: BodyModel,
    states: NDArray[np.float64],
    score: Callable[[int, NDArray[np.float64]], NDArray[np.float64]],
    params: RefindParams,
    rot: NDArray[np.float64],
    sh: NDArray[np.float64],
    axes: list[NDArray[np.int64]],
    n_keep: int = 0,
    own: list[tuple[float, NDArray[np.float64], dict[int, NDArray[np.float64]]]] | None = None,
) -> tuple[float, NDArray[np.float64], dict[int, NDArray[np.float64]], tuple[int, int, int]]:
    """The torso candidates of the rotations ``rot[axes[0]]`` about the neck
    and the shifts ``sh[axes[1]]``, ``sh[axes[2]]`` (x, y), scored as in
    :func:`refind_torso`: (the best score, its torso state, the states of
    the parts moved with it, its indices into ``rot``, ``sh``, ``sh``).
    With ``n_keep`` the best that many by the torso's own score are added to
    ``own`` as (its score, torso state, moved parts)."""
    i = model.index["torso"]
    x = states[i]
    neck = x[4:6] + x[[0, 2]]
    ir, ix, iy = (a.ravel() for a in np.meshgrid(*axes, indexing="ij"))
    rr, sx, sy = rot[ir], sh[ix], sh[iy]
    c, s = np.cos(rr), np.sin(rr)
    m = np.array([[x[0], x[1]], [x[2], x[3]]])
    cand = np.empty((rr.size, 6))
    # R m, and the hip rotated about the neck: t' = neck + R (t - neck) + shift
    cand[:, 0] = c * m[0, 0] - s * m[1, 0]
    cand[:, 1] = c * m[0, 1] - s * m[1, 1]
    cand[:, 2] = s * m[0, 0] + c * m[1, 0]
    cand[:, 3] = s * m[0, 1] + c * m[1, 1]
    d = x[4:6] - neck
    cand[:, 4] = neck[0] + c * d[0] - s * d[1] + sx
    cand[:, 5] = neck[1] + s * d[0] + c * d[1] + sy
    moved = _torso_children(model, states, cand, params.torso_reaim)
    ll = score(i, cand)
    if n_keep > 0 and own is not None:
        ll_own = np.where(np.isfinite(ll), ll, -np.inf)
        for k in np.argsort(-ll_own)[:n_keep]:
            if np.isfinite(ll_own[k]):
                own.append((float(ll_own[k]), cand[k], {j: xs[k] for j, xs in moved.items()}))
    if params.torso_children:  # the parts hanging from the torso, where the move puts them
        for j, xs in moved.items():
            if model.specs[j].parent == "torso":
                ll = ll + score(j, xs) - float(score(j, states[j][None])[0])
    k = int(np.argmax(np.where(np.isfinite(ll), ll, -np.inf)))
    return (
        float(ll[k]),
        cand[k],
        {j: xs[k] for j, xs in moved.items()},
        (int(ir[k]), int(ix[k]), int(iy[k])),
    )


def _torso_children(
    model: BodyModel, states: NDArray[np.float64], cand: NDArray[np.float64], reaim: bool
) -> dict[int, NDArray[np.float64]]:
    """Part index -> its states (K, 6) when the torso moves from its
    estimate to each of the K candidate states ``cand``: a part hanging from
    the torso (and everything below it) is shifted by the move of its joint
    point on the torso,
    or with ``reaim`` a limb (a part with parts below it) keeps its distal
    end and is re-aimed from the moved joint, the parts below it staying."""
    i = model.index["torso"]
    tmpl = model.templates[i]
    out: dict[int, NDArray[np.float64]] = {}
    for j, spec in enumerate(model.specs):
        if spec.parent != "torso" or spec.joint is None:
            continue
        q = np.asarray(tmpl.joints[spec.joint])
        move = (cand - states[i]) @ joint_map(q).T  # (K, 2): the joint point's move
        below = [c for c in range(len(model)) if _descends(model, c, j)]
        if reaim and below:
            out[j] = _reaim(states[j], move)
            continue
        for p in (j, *below):
            xs = np.repeat(states[p][None], len(cand), axis=0)
            xs[:, 4:6] += move
            out[p] = xs
    return out


def _reaim(x: NDArray[np.float64], move: NDArray[np.float64]) -> NDArray[np.float64]:
    """States (K, 6) of part ``x`` whose proximal end moves by ``move`` (K, 2)
    while its distal end (u = 1) stays: the similarity taking the old axis
    to the new one applied to the part's matrix."""
    far = x[4:6] + x[[0, 2]]
    start = x[4:6] + move
    a, b = far - x[4:6], far - start
    den = max(float(a @ a), 1e-12)
    c = (b @ a) / den
    s = (a[0] * b[:, 1] - a[1] * b[:, 0]) / den
    out = np.empty((len(move), 6))
    out[:, 0] = c * x[0] - s * x[2]
    out[:, 1] = c * x[1] - s * x[3]
    out[:, 2] = s * x[0] + c * x[2]
    out[:, 3] = s * x[1] + c * x[3]
    out[:, 4:6] = start
    return out


def hang_angles(model: BodyModel, states: NDArray[np.float64], parts: Sequence[int]) -> list[float]:
    """Hang angles (rad) of ``parts`` at ``states`` (for tests and diagnostics)."""
    return [_hang(states[i], model.direction) for i in parts]
