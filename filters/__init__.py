"""Estimation half of the testbench: the methods of Chen et al. (2019), sections 2-4.

- :mod:`filters.conventions` -- frames, quaternion order, DCM and Euler angles (the only owner);
- :mod:`filters.kinematics` -- quaternion kinematics, eq. (4)-(5);
- :mod:`filters.complementary` -- :class:`ComplementaryFilter` (eq. (8)-(9)) and
  :class:`AdaptiveComplementaryFilter` (eq. (10)-(11), rules 1-3);
- :mod:`filters.rls` -- :class:`RLSDenoiser` (eq. (12)-(17)) and :class:`RandomWeightedRLSDenoiser`
  (eq. (18)-(21));
- :mod:`filters.pipeline` -- :class:`Pipeline` (denoiser -> attitude filter).

Depends on numpy, scipy and numba only (never on mujoco or testbench), so it runs on logged data.
"""

from filters.complementary import (
    H_DEFAULT,
    KI_DEFAULT,
    KP_MAX,
    OMEGA_AM,
    AdaptiveComplementaryFilter,
    AttitudeResult,
    ComplementaryFilter,
    PILoop,
    adaptive_gain,
    pi_loop,
)
from filters.kinematics import exp_step, integrate_gyro, omega_matrix, quat_derivative
from filters.pipeline import Pipeline, PipelineResult
from filters.rls import RandomWeightedRLSDenoiser, RLSDenoiser

__all__ = [
    "AdaptiveComplementaryFilter",
    "AttitudeResult",
    "ComplementaryFilter",
    "H_DEFAULT",
    "KI_DEFAULT",
    "KP_MAX",
    "OMEGA_AM",
    "PILoop",
    "Pipeline",
    "PipelineResult",
    "RLSDenoiser",
    "RandomWeightedRLSDenoiser",
    "adaptive_gain",
    "exp_step",
    "integrate_gyro",
    "omega_matrix",
    "pi_loop",
    "quat_derivative",
]
