"""The simulated cameras' sensor: blur, shot and read noise, 8-bit output (pure, no clock).

A rendered frame is the ideal image in grey levels (0-255). A CCD of the paper's
class (Cohu 4810, monochrome 2/3-inch interline transfer, read through an 8-bit
frame grabber) adds, in this order:

1. optical blur: a Gaussian point spread of ``blur_sigma_px`` px (lens and the
   pixel's own aperture), applied to the ideal image I (grey levels);
2. shot noise: the signal is S = I * g electrons with g = full_well / 255 electrons
   per grey level; photon arrival is Poisson, variance S electrons^2;
3. read noise: Gaussian, ``read_noise_electrons`` rms, independent of the signal;
4. 8-bit quantisation: (S + noise) / g rounded to the nearest grey level and clipped
   to 0..255 (the grabber's ADC; a saturated lamp stays at 255).

So the grey-level variance of a pixel of mean level I is I / g + (read / g)^2 (plus
the 1/12 of rounding). The Poisson draw is taken in its Gaussian limit (exact to
well under a grey level for the ~10^2-10^4 electrons of these frames). The unit
normal deviates come from inverse-transform sampling through a 65536-entry table of
the normal quantiles, indexed by 16 random bits per pixel: three times cheaper than
numpy's ziggurat for a whole frame, exact to 1/65536 in probability, with the tails
cut at 4.3 sigma. The bits come from the ``numpy`` generator given, so a seeded arm
renders the same noisy frames every run.
"""

from __future__ import annotations

from functools import lru_cache
from statistics import NormalDist

import cv2
import numpy as np

from softarm_cli.config import CcdConfig



@lru_cache(maxsize=1)
def _quantiles() -> np.ndarray:
    """Unit normal quantiles at the centres of 65536 equal-probability bins (~40 ms once)."""
    inv = NormalDist().inv_cdf
    return np.array([inv((k + 0.5) / 65536) for k in range(65536)], dtype=np.float32)


class CcdSensor:
    """Turns an ideal uint8 frame into what the CCD and frame grabber deliver.

    ``apply`` does not block on anything but the computation (about 1 ms of CPU for
    565x350).
    """

    def __init__(self, cfg: CcdConfig, rng: np.random.Generator) -> None:
        self.enabled = bool(cfg.enabled)
        self.gain_e_per_level = float(cfg.full_well_electrons) / 255.0
        self.read_levels = float(cfg.read_noise_electrons) / self.gain_e_per_level
        self.blur_sigma_px = float(cfg.blur_sigma_px)
        self.rng = rng
        self._quantiles = _quantiles() if self.enabled else None
        self._buf: tuple[np.ndarray, ...] | None = None

    def variance_levels(self, mean_level: np.ndarray | float) -> np.ndarray | float:
        """Grey-level variance of a pixel of mean level ``mean_level`` before rounding."""
        return np.asarray(mean_level) / self.gain_e_per_level + self.read_levels ** 2

    def apply(self, ideal: np.ndarray) -> np.ndarray:
        """The sensor's uint8 (H, W) frame for the ideal uint8 (H, W) frame ``ideal``.

        Works in buffers kept per sensor (a new 0.8 MB array per step costs page faults
        that add up to more than the arithmetic); one sensor serves one camera thread."""
        if not self.enabled:
            return ideal
        if self._buf is None or self._buf[0].shape != ideal.shape:
            self._buf = (np.empty(ideal.shape, np.float32), np.empty(ideal.shape, np.float32),
                         np.empty(ideal.shape, np.float32))
        img, sd, noise = self._buf
        np.copyto(img, ideal, casting="unsafe")
        if self.blur_sigma_px > 0.0:
            cv2.GaussianBlur(img, (0, 0), self.blur_sigma_px, dst=img,
                             borderType=cv2.BORDER_REPLICATE)
        np.multiply(img, np.float32(1.0 / self.gain_e_per_level), out=sd)
        sd += np.float32(self.read_levels ** 2)
        np.sqrt(sd, out=sd)
        bits = np.frombuffer(self.rng.bytes(2 * img.size), dtype=np.uint16).reshape(img.shape)
        # "wrap" skips the bounds check a uint16 index can never fail (3-5x faster here)
        np.take(self._quantiles, bits, out=noise, mode="wrap")
        noise *= sd
        img += noise
        img += np.float32(0.5)  # round half up by truncation below, after clipping at 0
        np.clip(img, 0.0, 255.0, out=img)
        return img.astype(np.uint8)
