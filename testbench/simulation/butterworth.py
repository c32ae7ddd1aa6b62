"""The part's digital Butterworth low-pass as second-order sections, without ``scipy.signal``.

``scipy.signal`` imports ``scipy.stats`` with it: about 1 s and 25 MB of resident memory in every
process that builds an IMU model, ``testbench process`` included, which only needs the filter's
coefficients, its poles and its impulse response (the chain's noise calibration, issue 24, item 4).
These three small functions give what ``scipy.signal.butter(order, cutoff, fs=fs, output="sos")``,
``scipy.signal.sos2zpk`` and ``scipy.signal.sosfilt`` give for a low-pass, to rounding
(tests/test_butterworth.py: coefficients within 1e-13, responses within 1e-14 of scipy's, orders
1..8); the simulation still filters its signals with ``sosfilt`` on these coefficients.

The design is scipy's (``buttap`` -> ``lp2lp_zpk`` -> ``bilinear_zpk`` -> ``zpk2sos``): the analog
prototype's poles ``s_k = -exp(i pi m / (2N))``, ``m = -N+1, -N+3, ..., N-1``, scaled by the pre-warped
cut-off ``W = 2 fs tan(pi fc / fs)``, mapped by the bilinear transform ``z = (2 fs + s) / (2 fs - s)``
with ``N`` zeros at ``z = -1`` and the gain ``W^N / prod(2 fs - W s_k)``; sections of a conjugate
pole pair with two zeros at -1 (an odd order's real pole with one zero at -1 and a pole and zero at
0, whose zero ``zpk2sos``'s ``nearest`` pairing gives to the last section), the poles closest to the
unit circle in the last section and the gain in the first, as ``zpk2sos`` orders them.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def butter_lowpass_sos(order: int, cutoff_hz: float, fs_hz: float) -> FloatArray:
    """``scipy.signal.butter(order, cutoff_hz, btype="low", fs=fs_hz, output="sos")``, to rounding.

    Raises
    ------
    ValueError
        If ``order`` is not 1..8 or the cut-off is not inside (0, fs / 2).
    """
    if not 1 <= order <= 8:
        raise ValueError(f"butter_lowpass_sos: order must be 1..8, got {order}")
    if not 0.0 < cutoff_hz < fs_hz / 2.0:
        raise ValueError(f"butter_lowpass_sos: cut-off {cutoff_hz} Hz not inside (0, {fs_hz / 2.0}) Hz")
    m = np.arange(-order + 1, order, 2)
    prototype = -np.exp(1j * math.pi * m / (2 * order))
    fs = 2.0  # scipy normalises the frequency to fs = 2 before pre-warping
    warped = 2.0 * fs * math.tan(math.pi * (2.0 * cutoff_hz / fs_hz) / fs)
    analog = warped * prototype
    fs2 = 2.0 * fs
    poles = (fs2 + analog) / (fs2 - analog)
    gain = float(np.real(warped**order / np.prod(fs2 - analog)))
    sections = _pair(list(poles), order)
    sos = np.array(sections, dtype=np.float64)
    sos[0, :3] *= gain
    return sos


def _pair(poles: list[complex], order: int) -> list[list[float]]:
    """``zpk2sos``'s ``nearest`` pairing of Butterworth poles with their zeros (all real: ``-1``, and
    an odd order's added pole and zero at 0): from the last section back, the remaining pole closest
    to the unit circle, with its conjugate (or the nearest remaining real pole), and the two nearest
    remaining zeros."""
    zeros = [-1.0] * order
    # one of each conjugate pair; the real pole's rounding residue of imaginary part dropped
    pending = [complex(p.real, 0.0) if abs(p.imag) <= 1e-14 * abs(p) else complex(p) for p in poles]
    pending = [p for p in pending if p.imag >= 0.0]
    if order % 2:
        zeros.append(0.0)
        pending.append(0j)
    sections: list[list[float]] = []
    while pending:
        p1 = min(pending, key=lambda p: abs(1.0 - abs(p)))
        pending.remove(p1)
        if p1.imag != 0.0:
            den = [1.0, -2.0 * p1.real, p1.real * p1.real + p1.imag * p1.imag]
        else:
            p2 = min((p for p in pending if p.imag == 0.0), key=lambda p: abs(p - p1))
            pending.remove(p2)
            den = [1.0, -(p1.real + p2.real), p1.real * p2.real]
        z1 = min(zeros, key=lambda z: abs(z - p1))
        zeros.remove(z1)
        z2 = min(zeros, key=lambda z: abs(z - p1))
        zeros.remove(z2)
        sections.insert(0, [1.0, -(z1 + z2), z1 * z2, *den])
    return sections


def sos_poles(sos: FloatArray) -> NDArray[np.complex128]:
    """The poles of second-order sections (the roots of each denominator), as ``sos2zpk``'s."""
    roots = [np.roots(np.asarray(row[3:], dtype=np.float64)) for row in sos]
    return np.concatenate(roots) if roots else np.zeros(0, dtype=np.complex128)


def sos_impulse_response(sos: FloatArray, n: int) -> FloatArray:
    """The first ``n`` samples of the sections' response to a unit impulse: ``sosfilt(sos, [1, 0,
    ...])`` (direct form II transposed, sections in series), to rounding."""
    x = np.zeros(n)
    if n:
        x[0] = 1.0
    for b0, b1, b2, a0, a1, a2 in np.asarray(sos, dtype=np.float64).tolist():
        b0, b1, b2, a1, a2 = b0 / a0, b1 / a0, b2 / a0, a1 / a0, a2 / a0
        y = [0.0] * n
        z1 = z2 = 0.0
        for i, xi in enumerate(x.tolist()):
            yi = b0 * xi + z1
            z1 = b1 * xi - a1 * yi + z2
            z2 = b2 * xi - a2 * yi
            y[i] = yi
        x = np.array(y)
    return x


__all__ = ["butter_lowpass_sos", "sos_impulse_response", "sos_poles"]
