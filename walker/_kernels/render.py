"""Numba kernels of the walker model's geometry and textured rendering
(:mod:`walker.body`, :mod:`walker.render`), each with its NumPy twin there; part of
:mod:`walker._kernels`, which re-exports them."""

from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__: list[str] = []


# Model geometry (walker.body, walker.render): the NumPy twins' operations in their order,
# equal bit for bit (sin, cos are libm's in both; atan2, acos stay in NumPy).


@nb.njit(cache=True, fastmath=False, inline="always")
def _hang(phi, s):
    """``(s sin r, cos r)`` of the hanging angle ``phi`` degrees."""
    r = phi * (math.pi / 180.0)
    return s * math.sin(r), math.cos(r)


@nb.njit(cache=True, fastmath=False)
def body_points(u, v, ang, s, c, pts, absd):
    """Forward kinematics of ``N`` poses into ``pts`` ``(29, N, 2)`` and ``absd``
    ``(12, N)`` (index layout :data:`walker.body._FK_POINTS`), constants ``c`` from
    :func:`walker.body._fk_constants`; ``s`` = +-1.0. Twin:
    :func:`walker.body.forward_kinematics_ref`."""
    for i in range(u.shape[0]):
        torso = ang[i, 0]
        r = torso * (math.pi / 180.0)
        ux, uy = s * math.sin(r), -math.cos(r)
        cx, cy = u[i], v[i]
        hx, hy = cx - ux * c[0], cy - uy * c[0]
        sx, sy = hx + ux * c[1], hy + uy * c[1]
        nx, ny = hx + ux * c[2], hy + uy * c[2]
        head = torso + ang[i, 1]
        r = head * (math.pi / 180.0)
        vx, vy = s * math.sin(r), -math.cos(r)
        ex, ey = nx + vx * c[3], ny + vy * c[3]
        top = (cx + ux * c[0], cy + uy * c[0])
        head_top = (ex + vx * c[4], ey + vy * c[4])
        for k, (x, y) in enumerate(((cx, cy), (hx, hy), (sx, sy), (nx, ny), top, head_top)):
            pts[k, i, 0], pts[k, i, 1] = x, y
        pts[6, i, 0], pts[6, i, 1] = ex, ey
        absd[0, i], absd[1, i] = torso, head
        for side in range(2):
            b, q, a = 7 + 11 * side, 5 + 11 * side, 2 + 5 * side
            thigh = ang[i, 2 + side] - torso
            shank = thigh - ang[i, 4 + side]
            foot = shank + 90.0 + ang[i, 6 + side]
            arm = ang[i, 8 + side] - torso
            fore = arm + ang[i, 10 + side]
            dx, dy = _hang(thigh, s)
            kx, ky = hx + dx * c[q], hy + dy * c[q]
            dx, dy = _hang(shank, s)
            ax, ay = kx + dx * c[q + 1], ky + dy * c[q + 1]
            fx, fy = _hang(foot, s)
            mx, my = _hang(foot - 90.0, s)
            hcx = ax + mx * c[q + 4] - fx * c[q + 5]
            hcy = ay + my * c[q + 4] - fy * c[q + 5]
            tcx = ax + mx * c[q + 6] + fx * c[q + 7]
            tcy = ay + my * c[q + 6] + fy * c[q + 7]
            dx, dy = _hang(arm, s)
            lx, ly = sx + dx * c[q + 2], sy + dy * c[q + 2]
            dx, dy = _hang(fore, s)
            out = (
                (kx, ky),
                (ax, ay),
                (hcx, hcy),
                (tcx, tcy),
                (lx, ly),
                (lx + dx * c[q + 10], ly + dy * c[q + 10]),
                (lx + dx * c[q + 3], ly + dy * c[q + 3]),
                (hcx - fx * c[q + 8], hcy - fy * c[q + 8]),
                (tcx + fx * c[q + 9], tcy + fy * c[q + 9]),
                (hcx + mx * c[q + 8], hcy + my * c[q + 8]),
                (tcx + mx * c[q + 9], tcy + my * c[q + 9]),
            )
            for k, (x, y) in enumerate(out):
                pts[b + k, i, 0], pts[b + k, i, 1] = x, y
            absd[a, i], absd[a + 1, i], absd[a + 2, i] = arm, fore, thigh
            absd[a + 3, i], absd[a + 4, i] = shank, foot


@nb.njit(cache=True, fastmath=False)
def capsule_arcs(p0, p1, r0, r1, start1, span1, start0, span0, u, out):
    """The outlines of :func:`walker.render.capsule_polygons` into ``out`` ``(K, 2M, 2)``
    (``M = len(u)``): the arc around ``p1`` from ``start1`` over ``span1`` radians,
    then the arc around ``p0`` (the angles come from NumPy's atan2 and acos)."""
    m = u.shape[0]
    for k in range(p0.shape[0]):
        for j in range(m):
            t = start1[k] + span1[k] * u[j]
            out[k, j, 0] = p1[k, 0] + r1[k] * math.cos(t)
            out[k, j, 1] = p1[k, 1] + r1[k] * math.sin(t)
            t = start0[k] + span0[k] * u[j]
            out[k, m + j, 0] = p0[k, 0] + r0[k] * math.cos(t)
            out[k, m + j, 1] = p0[k, 1] + r0[k] * math.sin(t)


__all__ += ["body_points", "capsule_arcs"]


# walker.render.render_textured per part on its box, where its outline covers (elsewhere
# the twin's blend leaves the frame as it is): the twin's float32 operations.


@nb.njit(cache=True, fastmath=False)
def part_shading(x0, y0, g, alpha, textured, light, map_x, map_y):
    """Cylinder light and (``textured``) texture maps of one part where ``alpha > 0``;
    ``g`` float32: p0 (x, y), axis, normal, length, r0, r1 - r0, min radius, ambient,
    1 - ambient, shade, total length, th - 1, (tw - 1) / 2 (render_textured_ref's)."""
    one, zero = np.float32(1.0), np.float32(0.0)
    for r in range(alpha.shape[0]):
        y = np.float32(y0 + r) - g[1]
        for c in range(alpha.shape[1]):
            if alpha[r, c] == 0:
                continue
            x = np.float32(x0 + c) - g[0]
            along = x * g[2] + y * g[3]
            across = x * g[4] + y * g[5]
            frac = min(max(along / g[6], zero), one)
            rad = g[7] + g[8] * frac
            sig = min(max(across / max(rad, g[9]), -one), one)
            light[r, c] = (g[10] + g[11] * np.sqrt(one - sig * sig)) * g[12]
            if textured:
                map_y[r, c] = (along + g[7]) / g[13] * g[14]
                map_x[r, c] = (sig + one) * g[15]


@nb.njit(cache=True, fastmath=False)
def blend_part(out, x0, y0, alpha, light, colour, sample, textured):
    """``out`` box at ``(x0, y0)`` += alpha / 255 * (light * source - out), rounded;
    the source is ``sample`` (``textured``) or ``colour`` (float32 (3,))."""
    inv, half = np.float32(1.0 / 255.0), np.float32(0.5)
    zero, top = np.float32(0.0), np.float32(255.0)
    for r in range(alpha.shape[0]):
        for c in range(alpha.shape[1]):
            if alpha[r, c] == 0:
                continue
            a = np.float32(alpha[r, c]) * inv
            for q in range(out.shape[2]):
                src = np.float32(sample[r, c, q]) if textured else colour[q]
                reg = np.float32(out[y0 + r, x0 + c, q])
                reg = reg + a * (light[r, c] * src - reg)
                out[y0 + r, x0 + c, q] = np.uint8(min(max(reg + half, zero), top))


__all__ += ["part_shading", "blend_part"]
