"""Gyro integration only (:class:`GyroIntegrator`): the floor every attitude table shows (issue 23).

The complementary filters' own prediction (:mod:`filters.complementary`, one compiled step) with the
accelerometer correction switched off, so that a filter's error can be set against what its gyro
alone gives, integrated the same way.
"""

from __future__ import annotations

from typing import Any

from numpy.typing import ArrayLike

from filters.complementary import INTEGRATION_DEFAULT, INTEGRATION_READINGS, PIComplementaryFilter
from filters.conventions import STANDARD_GRAVITY
from filters.policy import InputPolicy, resolve_policy

__all__ = ["GyroIntegrator", "INTEGRATION_READINGS"]


class GyroIntegrator(PIComplementaryFilter):
    """Gyro integration only: the complementary filters' prediction with no accelerometer correction.

    The floor of the attitude estimators: what the gyro alone gives, integrated by the same compiled
    step as :class:`ComplementaryFilter`'s prior (the same ``integration`` rule, hostile-input handling
    and initialisation), with ``kp = ki = 0`` and the correction switched off -- so the accelerometer
    is used once, to initialise roll and pitch as the filters do (or ``initial_quaternion``), and never
    again (a gap ``dt > max_dt`` is propagated, not re-aligned). The bias is ``initial_bias`` (default
    zero, the filters' own start) throughout. The difference between a filter and this floor on the
    same gyro is what the accelerometer correction does; its error with an ideal gyro is the
    integration rule's own error.

    Parameters
    ----------
    integration : {"end_rate", "trapezoid", "midpoint"}, default "end_rate"
        See the module docstring.
    gravity, initial_quaternion, initial_bias, input_policy, **policy_fields
        As :class:`ComplementaryFilter`.
    """

    def __init__(
        self,
        *,
        integration: str = INTEGRATION_DEFAULT,
        gravity: float = STANDARD_GRAVITY,
        initial_quaternion: ArrayLike | None = None,
        initial_bias: ArrayLike | None = None,
        input_policy: InputPolicy | None = None,
        **policy_fields: Any,
    ) -> None:
        super().__init__(
            0.0, 0.0, gravity=gravity, initial_quaternion=initial_quaternion, initial_bias=initial_bias,
            input_policy=resolve_policy(input_policy, policy_fields, type(self).__name__),
            freeze_integral_when_rejected=False, integration=integration, correct=False,
        )  # fmt: skip

    @property
    def readings(self) -> dict[str, str]:
        """The readings this estimator uses (the integration rule)."""
        return {"integration": self.integration}

    @property
    def parameters(self) -> dict[str, float]:
        return {"gravity": self._gravity}

    def __repr__(self) -> str:
        return f"GyroIntegrator(integration={self.integration!r}, gravity={self._gravity!r})"
