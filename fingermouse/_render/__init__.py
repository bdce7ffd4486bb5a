"""Rendering helpers for :mod:`fingermouse.synth` (private module).

Everything here is vectorised numpy / OpenCV; nothing loops over pixels in
Python. Shapes are built from tapered capsules (a segment with a radius at
each end) evaluated as a signed distance field on a pixel grid, shaded as
rounded cylinders with a Lambert + Blinn model and composited back to front
as premultiplied BGR + alpha layers.

Coordinates are ``(x, y)`` pixels, x right, y down, pixel centres at integer
coordinates.

Modules: ``skin`` (tones, light, material), ``capsules`` (distance fields,
layers, chains and blobs), ``sprite`` (the hand), ``backgrounds``,
``photo_like`` (desk, paper, skin-toned wood, face, arms), ``imaging``
(lighting drift, sensor noise, JPEG); every name is re-exported here.
"""

from fingermouse._render.backgrounds import (
    BACKGROUNDS as _BASE_BACKGROUNDS,
)
from fingermouse._render.backgrounds import (
    background_cluttered,
    background_fabric,
    background_noise,
    background_plain,
    background_wood,
    fractal_noise,
)
from fingermouse._render.capsules import (
    Chain,
    Field,
    Layer,
    capsule_field,
    composite,
    coverage,
    render_blob,
    render_chain,
    shade,
)
from fingermouse._render.imaging import (
    Lighting,
    SensorNoise,
    SmoothSignal,
    jpeg_roundtrip,
    to_uint8,
)
from fingermouse._render.photo_like import PHOTO_LIKE_BACKGROUNDS
from fingermouse._render.skin import (
    F32,
    SKIN_TONES_RGB,
    Light,
    Skin,
    is_skin_like,
    perp,
    skin_bgr,
    skin_mask,
    smoothstep,
    unit,
)
from fingermouse._render.sprite import (
    SPRITE_BOX,
    Sprite,
    build_hand_sprite,
    draw_sprite,
    hand_outline_local,
    sprite_screen_bbox,
    warp_sprite,
)

#: Every background kind by name: the original ones, then the photo-like ones.
BACKGROUNDS = {**_BASE_BACKGROUNDS, **PHOTO_LIKE_BACKGROUNDS}

__all__ = [
    "BACKGROUNDS",
    "Chain",
    "F32",
    "Field",
    "Layer",
    "Light",
    "Lighting",
    "SKIN_TONES_RGB",
    "SPRITE_BOX",
    "SensorNoise",
    "Skin",
    "SmoothSignal",
    "Sprite",
    "background_cluttered",
    "background_fabric",
    "background_noise",
    "background_plain",
    "background_wood",
    "build_hand_sprite",
    "capsule_field",
    "composite",
    "coverage",
    "draw_sprite",
    "fractal_noise",
    "hand_outline_local",
    "is_skin_like",
    "jpeg_roundtrip",
    "perp",
    "render_blob",
    "render_chain",
    "shade",
    "skin_bgr",
    "skin_mask",
    "smoothstep",
    "sprite_screen_bbox",
    "to_uint8",
    "unit",
    "warp_sprite",
]
