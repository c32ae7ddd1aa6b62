"""How much of the static RLS/raw ratio is the assumed output chain: the ratio at 3 / 4 / 5 / 6 Hz.

The paper does not say how the 3DM-E10A filters its 20 Hz output; ``paper-3dm-e10a`` assumes a
2nd-order Butterworth at 5 Hz (f_out / 4) in a 1 kHz chain, and the static gyro error's correlation,
which the RLS predictor exploits, follows from that choice. These rows redo the study's two RLS
numbers on the static table with the chain's low-pass at other bandwidths, the gyro noise density
recalibrated each time so the raw RMSE still matches Table 2
(:func:`~testbench.simulation.imu_presets.paper_preset_at_bandwidth`):

- ``zero_rate``: RLS/raw gyro RMSE against the truth over the scored window (the study's
  ``rls<raw|static|truth``, the paper's Table 2 ratio), mean of the three axes;
- ``constant_rate``: the same error with a constant 1 deg/s true rate added
  (:func:`~testbench.evaluation.denoiser_fidelity.constant_rate_ratio`, the study's
  ``rls.constant_rate``), mean of the three axes.

Each over the study's seeds (replica ``k`` uses run seed ``experiment seed + k``, as the study), with
the default RLS reading. A ratio that moves with the bandwidth is a consequence of the assumed chain,
not a property of the denoiser alone: the claim's wording says so.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from filters import RLSDenoiser
from testbench.evaluation.denoiser_fidelity import constant_rate_ratio
from testbench.evaluation.metrics import gyro_rmse
from testbench.evaluation.readings_study import CONSTANT_RATE, VARIANTS
from testbench.evaluation.statistics import summarize
from testbench.simulation.imu_presets import PAPER_CHAIN_BANDWIDTH_HZ, paper_preset_at_bandwidth
from testbench.simulation.simulator import PhysicsTrace, measure

#: Chain bandwidths of the sensitivity rows (Hz); 5 Hz is the shipped preset's.
BANDWIDTHS_HZ: tuple[float, ...] = (3.0, 4.0, 5.0, 6.0)
#: The paper's static RLS/raw ratio (Table 2, mean of the three axes: 0.78, 0.77, 0.78).
PAPER_STATIC_RLS_RATIO = (0.78 + 0.77 + 0.78) / 3.0


def bandwidth_rows(
    trace: PhysicsTrace,
    physics_rate_hz: float,
    seed: int,
    warmup_s: float,
    replicas: int,
    bandwidths: Sequence[float] = BANDWIDTHS_HZ,
) -> dict[str, dict[str, list[float]]]:
    """Per bandwidth (key ``"5"`` for 5 Hz): ``zero_rate`` and ``constant_rate`` per replica."""
    rls_options = dict(next(v for v in VARIANTS if v.name == "default").rls)
    out: dict[str, dict[str, list[float]]] = {}
    for bw in bandwidths:
        imu = paper_preset_at_bandwidth(bw)
        zero, const = [], []
        for k in range(replicas):
            rec = measure(trace, imu, physics_rate_hz, seed + k)
            mask = rec.time >= rec.time[0] + warmup_s
            truth = rec.body_rate
            rls = RLSDenoiser(**rls_options).run(rec.gyro)
            zero.append(float(np.mean(gyro_rmse(rls, truth, mask) / gyro_rmse(rec.gyro, truth, mask))))
            ratio = constant_rate_ratio(lambda: RLSDenoiser(**rls_options), rec.gyro - truth, CONSTANT_RATE)
            const.append(float(np.mean(ratio)))
        out[f"{bw:g}"] = {"zero_rate": zero, "constant_rate": const}
    return out


def bandwidth_json(rows: dict[str, dict[str, list[float]]]) -> dict[str, Any]:
    """JSON-ready: bandwidth -> quantity -> mean, ci95 (Student t over the replicas) and values."""
    out: dict[str, Any] = {}
    for bw, qs in rows.items():
        out[bw] = {}
        for q, vals in qs.items():
            s = summarize(vals)
            out[bw][q] = {
                "mean": s.mean,
                "ci95": [s.ci_low, s.ci_high] if s.n > 1 else None,
                "values": list(vals),
            }
    return out


def bandwidth_markdown(rows: dict[str, dict[str, list[float]]]) -> list[str]:
    """The sensitivity table and its one-sentence reading."""
    from testbench.evaluation.formatting import fmt, markdown_table

    doc = bandwidth_json(rows)
    table = []
    for bw, qs in doc.items():
        cells = [f"{bw} Hz" + (" (preset)" if float(bw) == PAPER_CHAIN_BANDWIDTH_HZ else "")]
        for q in ("zero_rate", "constant_rate"):
            e = qs[q]
            ci = e["ci95"]
            cells.append(f"{fmt(e['mean'], 3)}" + (f" [{fmt(ci[0], 3)}, {fmt(ci[1], 3)}]" if ci else ""))
        table.append(cells)

    def nearest(q: str) -> str:
        return min(doc, key=lambda b: abs(doc[b][q]["mean"] - PAPER_STATIC_RLS_RATIO))

    zero = [doc[b]["zero_rate"]["mean"] for b in doc]
    const = [doc[b]["constant_rate"]["mean"] for b in doc]
    return [
        "### Bandwidth sensitivity of the static RLS/raw ratio",
        "",
        "The paper's output chain is not documented; `paper-3dm-e10a` assumes a 2nd-order Butterworth at "
        "5 Hz. The static RLS/raw gyro RMSE ratio with the chain's low-pass at other bandwidths (noise "
        "density recalibrated to Table 2's raw RMSE each time), mean of the three axes, 95 % interval "
        "over the study's seeds:",
        "",
        *markdown_table(["chain low-pass", "RLS/raw, zero true rate", "RLS/raw, 1 deg/s true rate"], table),
        "",
        f"Over {min(doc, key=float)} .. {max(doc, key=float)} Hz the zero-rate ratio runs from "
        f"{fmt(max(zero), 3)} to {fmt(min(zero), 3)} and the constant-rate ratio from {fmt(max(const), 3)} "
        f"to {fmt(min(const), 3)}. The paper's static ratio ({fmt(PAPER_STATIC_RLS_RATIO, 3)}) is met "
        f"closest at {nearest('zero_rate')} Hz at zero true rate (the paper's own condition) and at "
        f"{nearest('constant_rate')} Hz with a 1 deg/s true rate: a match with the paper's value is a "
        "consequence of the assumed chain, not a property of the denoiser alone.",
    ]


__all__ = [
    "BANDWIDTHS_HZ",
    "PAPER_STATIC_RLS_RATIO",
    "bandwidth_json",
    "bandwidth_markdown",
    "bandwidth_rows",
]
