"""White-light isochromatics: the Michel-Levy colour sequence as a lookup table over fringe order.

A circular polariscope in white light transmits, at wavelength lambda, ``sin^2(pi N
lambda0 / lambda)`` (dark field) or ``cos^2`` (bright field) of the light, where N is the
fringe order at the reference wavelength ``lambda0`` (the one the material fringe constant
f_sigma is given at; dispersion of the stress-optic coefficient is neglected). A camera
channel c records ``int S(lambda) s_c(lambda) T(N, lambda) dlambda`` over the illuminant's
spectrum S and the channel's sensitivity s_c; :func:`michel_levy` tabulates that, normalised
so that full transmission is 1 in every channel (a white-balanced camera), over N.

Illuminant: a 5000 K black body (a warm white back-light); sensitivities: Gaussians at 600,
540 and 460 nm (std 35, 40 and 30 nm), close to a consumer CMOS colour sensor. The result has
the familiar sequence: bright field white at N = 0, then straw, dark purple ("sensitive
tint") near N = 1, blue, green, yellow, red, ... washing out to a pale pink-green beyond N ~
4; dark field black at N = 0, grey, white, yellow, red, purple near N = 1, blue, green, ...
"""

from __future__ import annotations

import functools

import numpy as np

#: fringe-order range and step of the table (orders above ORDER_MAX are clipped to it:
#: there the colours have washed out to the mean, 0.5)
ORDER_MAX = 12.0
ORDER_STEP = 0.005

_WAVELENGTHS = np.arange(400.0, 701.0, 2.0)          # nm
_CAMERA = ((600.0, 35.0), (540.0, 40.0), (460.0, 30.0))  # (peak, std) nm of R, G, B


def _planck(lam_nm: np.ndarray, temp_k: float) -> np.ndarray:
    lam = lam_nm * 1e-9
    return 1.0 / (lam ** 5 * (np.exp(1.4388e-2 / (lam * temp_k)) - 1.0))


@functools.lru_cache(maxsize=8)
def michel_levy(polarity: str = "bright", *, wavelength_nm: float = 550.0,
                temperature_k: float = 5000.0) -> tuple[np.ndarray, np.ndarray]:
    """The colour of each fringe order in a white-light circular polariscope.

    Parameters
    ----------
    polarity : "bright" (cos^2: parallel circular polarisers) or "dark" (sin^2: crossed).
    wavelength_nm : reference wavelength of the fringe order N, nm.
    temperature_k : colour temperature of the black-body illuminant, K.

    Returns
    -------
    orders : (K,) float64 fringe orders 0, ORDER_STEP, ..., ORDER_MAX.
    rgb : (K, 3) float64 relative transmission per camera channel, in [0, 1]: exactly 1
        (bright field) or 0 (dark field) at N = 0.
    """
    if polarity not in ("bright", "dark"):
        raise ValueError(f"polarity: {polarity!r} is not 'bright' or 'dark'")
    lam = _WAVELENGTHS
    sens = np.stack([np.exp(-0.5 * ((lam - mu) / sd) ** 2) for mu, sd in _CAMERA])
    w = sens * _planck(lam, temperature_k)[None, :]
    w /= w.sum(axis=1, keepdims=True)                       # (3, L): white balance
    orders = np.arange(0.0, ORDER_MAX + ORDER_STEP / 2, ORDER_STEP)
    s2 = np.sin(np.pi * orders[:, None] * (wavelength_nm / lam)[None, :]) ** 2   # (K, L)
    dark = s2 @ w.T                                          # (K, 3)
    rgb = 1.0 - dark if polarity == "bright" else dark
    return orders, np.clip(rgb, 0.0, 1.0)


def order_colours(order: np.ndarray, polarity: str = "bright", *,
                  wavelength_nm: float = 550.0) -> np.ndarray:
    """Relative RGB transmission at each fringe order (linear interpolation of the table).

    Parameters
    ----------
    order : (...) fringe orders N >= 0 at ``wavelength_nm`` (clipped to [0, ORDER_MAX]).
    polarity, wavelength_nm : see :func:`michel_levy`.

    Returns
    -------
    (..., 3) float32 transmission in [0, 1].
    """
    orders, rgb = michel_levy(polarity, wavelength_nm=float(wavelength_nm))
    q = np.clip(np.asarray(order, np.float32), 0.0, ORDER_MAX) / np.float32(ORDER_STEP)
    k = np.minimum(q.astype(np.int64), len(orders) - 2)
    t = (q - k)[..., None]
    lut = rgb.astype(np.float32)
    return (lut[k] * (1 - t) + lut[k + 1] * t).astype(np.float32)


def compose_rgb(cov: np.ndarray, order: np.ndarray, *, polarity: str = "bright",
                backlight=(0.95, 0.90, 0.78), tint=(0.50, 0.85, 0.45), extinction: float = 0.03,
                wavelength_nm: float = 550.0) -> np.ndarray:
    """The ideal colour frame of dyed disks on a coloured back-light in a white-light polariscope.

    Outside the disks the polariscope passes the back-light (bright field) or extinguishes it
    (dark field); through a disk the light is the back-light times the dye's transmission
    ``tint`` times the Michel-Levy colour of the local fringe order. The polarisers leak
    ``extinction`` of the light in dark field and absorb it in bright field, as in the
    monochrome render.

    Parameters
    ----------
    cov : (H, W) disk coverage in [0, 1].
    order : (H, W) fringe order N at ``wavelength_nm`` (s1 - s2 over f_sigma).
    polarity : "bright" or "dark".
    backlight, tint : RGB in [0, 1].
    extinction : polariser leak (dark field) / loss (bright field), fraction.
    wavelength_nm : see :func:`michel_levy`.

    Returns
    -------
    (H, W, 3) float32 in [0, 1].
    """
    back = np.asarray(backlight, np.float32)
    col = order_colours(order, polarity, wavelength_nm=wavelength_nm)
    col *= np.asarray(tint, np.float32)
    c = cov.astype(np.float32)[..., None]
    outside = np.float32(1.0 if polarity == "bright" else 0.0)
    t = back * ((1 - c) * outside + c * col)
    if polarity == "dark":
        return extinction * back + (1 - extinction) * t
    return (1 - extinction) * t
