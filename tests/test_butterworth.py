"""The Butterworth low-pass without ``scipy.signal`` (testbench/simulation/butterworth.py) against
``scipy.signal`` itself: coefficients, poles and impulse responses, orders 1..8, cut-offs from far
below to just under Nyquist (where ``zpk2sos``'s pairing changes)."""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pytest
from scipy import signal

from testbench.simulation.butterworth import butter_lowpass_sos, sos_impulse_response, sos_poles

CASES = [
    (5.0, 1000.0),
    (50.0, 1000.0),
    (0.5, 100.0),
    (0.01, 1000.0),
    (200.0, 1000.0),
    (333.0, 1000.0),
    (499.0, 1000.0),
    (249.0, 500.0),
    (20.0, 100.0),
]
#: Stated bounds (tests/README.md: another library's numbers to a tolerance, never its last bit).
COEFF_RTOL = 1e-12
RESPONSE_ATOL = 1e-14


@pytest.mark.parametrize("order", range(1, 9))
@pytest.mark.parametrize(("cutoff", "fs"), CASES)
def test_matches_scipy(order: int, cutoff: float, fs: float) -> None:
    with warnings.catch_warnings():  # scipy warns of ill-conditioned numerators at low cut-offs
        warnings.simplefilter("ignore")
        ref = signal.butter(order, cutoff, btype="low", fs=fs, output="sos")
        ref_poles = signal.sos2zpk(ref)[1]
    ours = butter_lowpass_sos(order, cutoff, fs)
    assert ours.shape == ref.shape
    np.testing.assert_allclose(ours, ref, rtol=COEFF_RTOL, atol=0.0)
    impulse = np.zeros(2000)
    impulse[0] = 1.0
    np.testing.assert_allclose(
        sos_impulse_response(ref, 2000), signal.sosfilt(ref, impulse), rtol=0.0, atol=RESPONSE_ATOL
    )
    np.testing.assert_allclose(
        np.sort_complex(sos_poles(ref)), np.sort_complex(ref_poles), rtol=1e-12, atol=1e-15
    )


def test_unit_dc_gain_and_stable() -> None:
    for order in range(1, 9):
        sos = butter_lowpass_sos(order, 5.0, 1000.0)
        dc = np.prod(sos[:, :3].sum(axis=1) / sos[:, 3:].sum(axis=1))
        assert dc == pytest.approx(1.0, rel=1e-9)
        assert np.all(np.abs(sos_poles(sos)) < 1.0)


@pytest.mark.parametrize(
    ("order", "cutoff", "fs"), [(0, 5.0, 1000.0), (9, 5.0, 1000.0), (2, 500.0, 1000.0), (2, 0.0, 1.0)]
)
def test_refuses_out_of_range(order: int, cutoff: float, fs: float) -> None:
    with pytest.raises(ValueError):
        butter_lowpass_sos(order, cutoff, fs)


def test_imu_model_needs_no_scipy_signal() -> None:
    """Building the paper preset (its chain's noise calibration) no longer imports scipy.signal."""
    code = (
        "import sys\n"
        "from testbench.simulation.imu_presets import get_preset\n"
        "get_preset('paper-3dm-e10a').gyro.white_sigma(100.0)\n"
        "print('scipy.signal' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
