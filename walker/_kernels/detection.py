"""Numba kernels of walker detection's per-frame masks (:mod:`walker.detect_masks`),
each with its NumPy twin (the expressions they replace); part of :mod:`walker._kernels`.

Imported from this submodule directly (not re-exported by the package), so that a
change here does not touch the numba cache of ``walker/_kernels/__init__.py``.
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = [
    "hysteresis_keep",
    "hysteresis_keep_ref",
]


# --------------------------------------------------------------------------- hysteresis
# The weak foreground's connected components that hold a sure pixel are kept.


@nb.njit(cache=True, fastmath=False)
def hysteresis_keep(labels, n, fg, extra, use_extra, out):
    """``out`` ``(M, N)`` uint8: 255 on the pixels whose component of ``labels``
    ``(M, N)`` int32 (``n`` labels, 0 the background) holds a pixel of ``fg`` ``(M, N)``
    bool, or (``use_extra``) where ``extra`` ``(M, N)`` bool is True; 0 elsewhere.
    C-contiguous arrays."""
    lab = labels.ravel()
    sure = fg.ravel()
    res = out.ravel()
    table = np.zeros(n, np.uint8)  # 255 for the components kept
    for i in range(lab.shape[0]):
        if sure[i]:
            table[lab[i]] = 255
    table[0] = 0
    for i in range(lab.shape[0]):
        res[i] = table[lab[i]]
    if use_extra:
        more = extra.ravel()
        for i in range(lab.shape[0]):
            if more[i]:
                res[i] = 255
    return out


def hysteresis_keep_ref(labels, n, fg, extra=None):
    """NumPy twin of :func:`hysteresis_keep` (the expressions it replaced)."""
    keep = np.zeros(n, bool)
    keep[labels[fg]] = True
    keep[0] = False
    mask = keep[labels]
    if extra is not None:
        mask = mask | extra
    return mask.view(np.uint8) * np.uint8(255)
