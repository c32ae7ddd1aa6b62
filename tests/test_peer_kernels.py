"""The compiled peers (testbench/evaluation/peer_kernels.py, the default of ``PeerFilter``) against
ahrs 0.4.0's own objects (``implementation="ahrs"``, one Python call per sample) and against ahrs'
batch mode (``Mahony(gyr=, acc=, q0=).Q``, an independent loop).

Equality level (tests/README.md's policy: another library's numbers): **within rounding**, not bit
for bit. The kernels transcribe ahrs' operation order, but ahrs' ``np.linalg.norm``, ``@`` and
``np.linalg.inv`` are OpenBLAS/LAPACK kernels chosen per CPU (on an AMD EPYC they differ from the
Haswell kernels in the last bit), so the bits are one machine's. The tolerance of every quaternion,
Mahony bias and EKF covariance is :data:`tolerances.SAFETY` times ahrs' own spread when its gyro
and accelerometer inputs move by 2 ulps (:func:`tolerances.perturbation_spread`): the filters'
sensitivity to rounding, measured on the reference. It is ~1e-16 for Mahony and the EKF on the
recordings and up to ~3e-11 for Madgwick, whose normalised gradient step divides by a vanishing
gradient at convergence; the measured kernel-vs-ahrs differences are 0.1 to 1 times the spread.
``test_the_tolerance_catches_a_gain_off_by_1e_6`` shows a plausible kernel bug fails it by orders
of magnitude. Chunked feeding against one call stays bit for bit (the project's own invariant).
Fusion: the compiled kernel (testbench/evaluation/fusion_kernel.py) against the per-sample
imufusion adapter, to float32 rounding (the kernel itself: tests/test_fusion_kernel.py).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from filters import conventions as cv

ahrs = pytest.importorskip("ahrs")
pytest.importorskip("imufusion")

from tolerances import SAFETY, U, perturbation_spread, rel_tol_for  # noqa: E402

from testbench.application.config import config_from_table, read_toml  # noqa: E402
from testbench.core.paths import experiments_dir  # noqa: E402
from testbench.evaluation import peer_kernels  # noqa: E402
from testbench.evaluation.peers import AHRS_PEERS, PEERS, FrameMap, PeerFilter, run_ahrs  # noqa: E402
from testbench.simulation.simulator import measure, simulate_truth  # noqa: E402

pytestmark = pytest.mark.numeric

DT = 0.05
G = cv.STANDARD_GRAVITY
#: Input perturbation of the spread, in float64 ulps: 2 (Fusion: 2 float32 ulps, its working type).
SPREAD_ULPS = {"fusion": 2.0 * 2**29}


def _recorded(name: str, duration_s: float = 40.0) -> tuple[np.ndarray, np.ndarray]:
    """A short simulated recording of an experiment (paper IMU preset: noise, bias, chain filter)."""
    path = experiments_dir() / name
    table = read_toml(path)
    table["experiment"]["duration_s"] = duration_s
    cfg = config_from_table(table, base_dir=path.parent)
    rec = measure(simulate_truth(cfg), cfg.imu, cfg.physics_rate_hz, 11001)
    assert rec.dt == DT and cfg.imu.name == "paper-3dm-e10a"
    return rec.gyro, rec.accel


def _random(n: int = 600, seed: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """Random rates (up to ~3 rad/s) and accelerometer directions; exact-zero gyro rows (the trap,
    including an underflowing |gyro|) and zero-accelerometer rows (correction skipped / EKF holds)."""
    rng = np.random.default_rng(seed)
    gyro = rng.standard_normal((n, 3)) * rng.uniform(0.01, 2.0, (n, 1))
    accel = Rotation.random(n, random_state=seed).apply([0.0, 0.0, G]) + 0.3 * rng.standard_normal((n, 3))
    gyro[[1, 2, 50, 51, 52, 300]] = 0.0
    gyro[400] = [1e-170, 0.0, 0.0]  # |gyro| underflows to 0 in np.linalg.norm: trapped as well
    accel[[3, 60, 61, 301]] = 0.0
    accel[52] = 0.0  # zero gyro and zero accel
    return gyro, accel


DATA = {
    "swing": lambda: _recorded("swing.toml"),
    "static": lambda: _recorded("static.toml"),
    "random": _random,
}
_CACHE: dict[str, tuple[np.ndarray, np.ndarray]] = {}


def data(name: str) -> tuple[np.ndarray, np.ndarray]:
    if name not in _CACHE:
        _CACHE[name] = DATA[name]()
    return _CACHE[name]


def tolerance(peer: str, gyro: np.ndarray, accel: np.ndarray, **kwargs: object) -> tuple[float, float]:
    """``(tol_q, tol_b)``: SAFETY times ahrs' own spread (``implementation="ahrs"``) under 2-ulp input
    perturbations, floored at 4 ulps of a unit quaternion (see the module docstring)."""

    def ref(g: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return run_ahrs(peer, g, a, DT, implementation="ahrs", **kwargs)  # type: ignore[arg-type]

    spread = perturbation_spread(ref, [gyro, accel], ulps=SPREAD_ULPS.get(peer, 2.0))
    return SAFETY * spread[0] + 8 * U, SAFETY * spread[1] + 8 * U


def assert_same(
    peer: str,
    got: tuple[np.ndarray, np.ndarray],
    ref: tuple[np.ndarray, np.ndarray],
    tol: tuple[float, float],
) -> None:
    """Quaternions and biases within ``tol`` (:func:`tolerance`), the shapes equal."""
    (q, b), (q_ref, b_ref) = got, ref
    assert q.shape == q_ref.shape and b.shape == b_ref.shape
    assert np.abs(q - q_ref).max() <= tol[0], (peer, np.abs(q - q_ref).max(), tol[0])
    assert np.abs(b - b_ref).max() <= tol[1], (peer, np.abs(b - b_ref).max(), tol[1])
    if peer != "mahony":
        assert not b.any()


@pytest.mark.parametrize("name", DATA)
@pytest.mark.parametrize("peer", PEERS)
def test_compiled_equals_ahrs_objects(peer: str, name: str) -> None:
    gyro, accel = data(name)
    q0 = None if name != "random" else Rotation.random(random_state=1).as_quat()[[3, 0, 1, 2]]
    compiled = PeerFilter(peer, q0=q0)
    got = compiled.run_arrays(gyro, accel, DT)
    assert compiled.implementation == "compiled"
    ref = run_ahrs(peer, gyro, accel, DT, q0=q0, implementation="ahrs")
    assert_same(peer, got, ref, tolerance(peer, gyro, accel, q0=q0))


def _ahrs_batch(
    peer: str, gyro: np.ndarray, accel: np.ndarray, q0: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """ahrs' own batch loop: ``(Q, b)`` (Mahony), ``(Q, P)`` (EKF) or ``(Q, [])`` (Madgwick)."""
    if peer == "mahony":
        ref = ahrs.filters.Mahony(gyr=gyro, acc=accel, frequency=1 / DT, q0=q0)
        return ref.Q, ref.b
    if peer == "madgwick":
        return ahrs.filters.Madgwick(gyr=gyro, acc=accel, frequency=1 / DT, q0=q0).Q, np.zeros(0)
    ref = ahrs.filters.EKF(gyr=gyro, acc=accel, frequency=1 / DT, q0=q0)
    return ref.Q, ref.P


@pytest.mark.parametrize("peer", AHRS_PEERS)
def test_kernels_equal_ahrs_batch_mode(peer: str) -> None:
    """The kernels called directly against ahrs' own batch loop (``Q = Filter(gyr, acc, q0=).Q``),
    including the final Mahony bias ``b`` and the EKF's ``P`` (no adapter on either side); the
    tolerance is SAFETY times the batch loop's own 2-ulp spread (module docstring)."""
    gyro, accel = data("random")
    q0 = Rotation.random(random_state=2).as_quat()[[3, 0, 1, 2]]
    n = gyro.shape[0]
    q = np.empty((n, 4))
    q[0] = q0 / np.linalg.norm(q0)
    two = peer_kernels.POW_TWO
    ref_q, ref_state = _ahrs_batch(peer, gyro, accel, q0)
    spread = perturbation_spread(lambda g, a: _ahrs_batch(peer, g, a, q0), [gyro, accel])
    tol_q, tol_state = SAFETY * spread[0] + 8 * U, SAFETY * spread[1] + 8 * U
    state = np.zeros(0)
    if peer == "mahony":
        state = np.zeros(3)
        steps = np.array([DT])  # one step: uniform sampling
        peer_kernels.mahony_imu(q[0], gyro, accel, state, 1.0, 0.3, steps, two, q, np.empty((n, 3)), 1)
    elif peer == "madgwick":
        peer_kernels.madgwick_imu(q[0], gyro, accel, 0.033, np.array([DT]), two, q, 1)
    else:
        state = np.identity(4)
        peer_kernels.ekf_imu(
            q[0], gyro, accel, state, 0.3**2, 0.5**2, np.array([0.0, 0.0, 1.0]), np.array([DT]), two, q, 1
        )  # fmt: skip
    assert np.abs(q - ref_q).max() <= tol_q, (np.abs(q - ref_q).max(), tol_q)
    assert state.shape == ref_state.shape
    assert np.abs(state - ref_state).max(initial=0.0) <= tol_state, (
        np.abs(state - ref_state).max(),
        tol_state,
    )


def test_inv3_is_numpys_inv() -> None:
    """The EKF's 3x3 inverse against ``np.linalg.inv`` (LAPACK ``dgesv`` through OpenBLAS, whose bits
    depend on the CPU's kernel) on random matrices that take every pivoting path of the LU (not
    only the near-diagonal S of the EKF). Tolerance: the LU inverse's forward-error bound
    ``rel_tol_for(kappa(S), 3)`` of ``max |S^-1|`` (3 roundings on the longest path of a 3x3
    elimination, ``kappa`` the 2-norm condition number); a wrong pivot or a transposed result is
    O(1) off."""
    rng = np.random.default_rng(7)
    lu, piv, out = np.empty((3, 3)), np.zeros(3, dtype=np.int64), np.empty((3, 3))
    pivots = set()
    for _ in range(3000):
        s = rng.standard_normal((3, 3)) * rng.uniform(0.01, 100.0)
        peer_kernels.inv3(s, lu, piv, out)
        pivots.add(tuple(piv))
        ref = np.linalg.inv(s)
        tol = rel_tol_for(np.linalg.cond(s), 3) * np.abs(ref).max()
        assert np.abs(out - ref).max() <= tol, (s, np.abs(out - ref).max(), tol)
    assert len(pivots) == 6  # all row orders
    with pytest.raises(ValueError, match="Singular"):
        peer_kernels.inv3(np.ones((3, 3)), lu, piv, out)


def test_zero_gyro_trap_and_zero_accel_are_ahrs() -> None:
    """The data exercise the branches: trapped samples return the normalised a-priori q and leave
    Mahony's b alone; a zero accelerometer leaves b alone (Mahony) and q (EKF) unchanged."""
    gyro, accel = data("random")
    qm, bm = run_ahrs("mahony", gyro, accel, DT)
    qe, _ = run_ahrs("ekf", gyro, accel, DT)
    for k in (2, 51, 52, 400):  # zero gyro (400: underflowing norm)
        np.testing.assert_allclose(qm[k], qm[k - 1], rtol=0, atol=1e-15)
        assert np.array_equal(bm[k], bm[k - 1])
    for k in (3, 61, 301):  # zero accel, gyro non-zero: q moves, b does not
        assert np.array_equal(bm[k], bm[k - 1]) and not np.allclose(qm[k], qm[k - 1])
        assert np.array_equal(qe[k], qe[k - 1])


#: A plausible kernel bug: one gain off by 1e-6 relative (a mistyped constant, a float32 literal).
BUGS = {
    "mahony": ({"k_P": 1.0}, {"k_P": 1.0 * (1 + 1e-6)}),
    "madgwick": ({"gain": 0.033}, {"gain": 0.033 * (1 + 1e-6)}),
    "ekf": ({"noises": [0.3**2, 0.5**2, 0.8**2]}, {"noises": [0.3**2, 0.5**2 * (1 + 1e-6), 0.8**2]}),
}


@pytest.mark.parametrize("peer", BUGS)
def test_the_tolerance_catches_a_gain_off_by_1e_6(peer: str) -> None:
    """The tolerance is not vacuous: a gain off by 1e-6 (relative) is > 100 times outside it, on the
    recording where the filters are least sensitive to rounding (Madgwick's spread is its largest)."""
    gyro, accel = data("swing")
    right, wrong = BUGS[peer]
    ref = run_ahrs(peer, gyro, accel, DT, params=right, implementation="ahrs")
    tol_q, _ = tolerance(peer, gyro, accel, params=right)
    ok = run_ahrs(peer, gyro, accel, DT, params=right)
    off = run_ahrs(peer, gyro, accel, DT, params=wrong)
    assert np.abs(ok[0] - ref[0]).max() <= tol_q
    assert np.abs(off[0] - ref[0]).max() > 100 * tol_q, (np.abs(off[0] - ref[0]).max(), tol_q)


@pytest.mark.parametrize("peer", PEERS)
def test_chunks_equal_one_call(peer: str) -> None:
    """Consecutive chunks equal one call, bit for bit, in both implementations."""
    gyro, accel = data("random")
    cuts = [0, 1, 2, 120, 121, 400, gyro.shape[0]]
    for impl in ("compiled", "ahrs"):
        whole = PeerFilter(peer, implementation=impl).run_arrays(gyro, accel, DT)
        f = PeerFilter(peer, implementation=impl)
        parts = [f.run_arrays(gyro[i:j], accel[i:j], DT) for i, j in zip(cuts[:-1], cuts[1:], strict=True)]
        assert np.array_equal(np.concatenate([p[0] for p in parts]), whole[0])
        assert np.array_equal(np.concatenate([p[1] for p in parts]), whole[1])
    chunked = PeerFilter(peer)
    got = [chunked.run_arrays(gyro[i:j], accel[i:j], DT) for i, j in zip(cuts[:-1], cuts[1:], strict=True)]
    got_q = np.concatenate([p[0] for p in got])
    got_b = np.concatenate([p[1] for p in got])
    ref = run_ahrs(peer, gyro, accel, DT, implementation="ahrs")
    assert_same(peer, (got_q, got_b), ref, tolerance(peer, gyro, accel))


PARAMS = [
    ("mahony", {"k_P": 0.7, "k_I": 0.05}),
    ("mahony", {"kp": 2.0, "ki": 0.01, "b0": np.array([0.01, -0.02, 0.003])}),
    ("mahony", {"Dt": 0.04}),
    ("madgwick", {"gain": 0.1}),
    ("madgwick", {"beta": 0.2}),
    ("madgwick", {"gain_imu": 0.05, "Dt": 0.06}),
    ("ekf", {"noises": [0.1**2, 0.3**2, 0.5**2]}),
    ("ekf", {"var_gyr": 0.01, "var_acc": 0.02, "P": 0.5 * np.identity(4)}),
    ("ekf", {"Dt": 0.04}),
    ("fusion", {"gain": 0.3, "acceleration_rejection": 5.0}),
]


@pytest.mark.parametrize(("peer", "params"), PARAMS, ids=[f"{p}-{'-'.join(k)}" for p, k in PARAMS])
def test_non_default_params(peer: str, params: dict) -> None:
    gyro, accel = data("swing")
    got = run_ahrs(peer, gyro, accel, DT, params=params)
    ref = run_ahrs(peer, gyro, accel, DT, params=params, implementation="ahrs")
    assert_same(peer, got, ref, tolerance(peer, gyro, accel, params=params))
    default = run_ahrs(peer, gyro, accel, DT)
    assert not np.array_equal(got[0], default[0])  # the parameter reached the kernel


def test_ekf_enu_frame_and_negated_accel() -> None:
    """``frame='ENU'`` (a_ref = -z) with the gravity vector: the compiled EKF follows ahrs."""
    gyro, accel = data("swing")
    frames = FrameMap(ekf_frame="ENU")
    got = run_ahrs("ekf", gyro, -accel, DT, frames=frames)
    ref = run_ahrs("ekf", gyro, -accel, DT, frames=frames, implementation="ahrs")
    assert_same("ekf", got, ref, tolerance("ekf", gyro, -accel, frames=frames))


def test_unmodelled_state_falls_back_to_ahrs_and_bad_implementation() -> None:
    gyro, accel = data("random")
    f = PeerFilter("ekf", params={"P": np.identity(3)})  # not 4x4: the kernel does not model it
    with pytest.raises(ValueError):
        f.run_arrays(gyro, accel, DT)  # ahrs' own error
    assert f.implementation == "ahrs"
    with pytest.raises(ValueError, match="unknown implementation"):
        PeerFilter("mahony", implementation="numba")
