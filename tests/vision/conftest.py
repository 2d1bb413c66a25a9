"""Synthetic camera frames for the vision tests: anti-aliased lights at known positions.

Positions are continuous image coordinates in px (x right, y down, origin at the
top-left corner of the top-left pixel; pixel (i, j) has its centre at (i + 0.5, j + 0.5)),
the convention of softarm_cli.vision.lights.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

WIDTH, HEIGHT = 565, 350


def render_frame(lights, *, rng: np.random.Generator, background: float = 20.0,
                 noise: float = 2.0, peak: float = 255.0, shape=(HEIGHT, WIDTH),
                 kind: str = "disc", supersample: int = 16, gain: float = 1.0) -> np.ndarray:
    """A uint8 frame with one light per (x, y, radius_px) in ``lights``.

    ``kind="disc"``: a uniformly bright disc whose edge pixels are exactly
    anti-aliased (coverage from supersample x supersample samples per pixel), lights
    clipped at ``peak`` like a saturated sensor. ``kind="gauss"``: a Gaussian spot of
    standard deviation radius/2, integrated over each pixel (erf), scaled by ``gain``
    (above 1 the core saturates). Lights add; the total is clipped to ``peak``, then
    Gaussian noise of ``noise`` grey levels is added.
    """
    h, w = shape
    signal = np.zeros(shape, dtype=np.float64)
    for x, y, r in lights:
        reach = int(math.ceil(2.5 * r)) + 2
        i0, i1 = max(int(math.floor(x)) - reach, 0), min(int(math.floor(x)) + reach + 1, w)
        j0, j1 = max(int(math.floor(y)) - reach, 0), min(int(math.floor(y)) + reach + 1, h)
        if i0 >= i1 or j0 >= j1:
            continue  # wholly outside the frame
        if kind == "disc":
            s = supersample
            sub = (np.arange(s) + 0.5) / s
            xs = (np.arange(i0, i1)[:, None] + sub[None, :]).ravel()  # sample x per column
            ys = (np.arange(j0, j1)[:, None] + sub[None, :]).ravel()
            inside = ((xs[None, :] - x) ** 2 + (ys[:, None] - y) ** 2) <= r * r
            cov = inside.reshape(j1 - j0, s, i1 - i0, s).mean(axis=(1, 3))
        elif kind == "gauss":
            sd = r / 2.0
            erf = np.vectorize(math.erf)
            ex = np.diff(erf((np.arange(i0, i1 + 1) - x) / (sd * math.sqrt(2)))) / 2.0
            ey = np.diff(erf((np.arange(j0, j1 + 1) - y) / (sd * math.sqrt(2)))) / 2.0
            # peak-normalised: the centre pixel of a pixel-centred spot is near 1
            norm = (math.erf(0.5 / (sd * math.sqrt(2)))) ** 2
            cov = np.outer(ey, ex) / norm
        else:
            raise ValueError(kind)
        signal[j0:j1, i0:i1] += gain * cov
    img = background + (peak - background) * np.minimum(signal, 1.0)
    img = img + rng.normal(0.0, noise, size=shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


@pytest.fixture
def render():
    return render_frame
