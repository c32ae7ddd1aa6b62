"""The compiled peers (testbench/evaluation/peer_kernels.py, the default of ``PeerFilter``) against
ahrs 0.4.0's own objects (``implementation="ahrs"``, one Python call per sample) and against ahrs'
batch mode (``Mahony(gyr=, acc=, q0=).Q``, an independent loop).

Equality level (what the assertions below hold): **bit for bit** -- every quaternion and every
bias sample (``np.array_equal``) of Mahony, Madgwick and the EKF, on recorded paper-IMU data,
random rotations and rates, zero-gyro and zero-accelerometer samples, chunked feeding and
non-default parameters; the EKF's covariance too. This pins NumPy's OpenBLAS summation orders
(``ddot``, ``dgemv``, ``dgemm``, ``dgesv``) and libm's ``pow`` (see peer_kernels' docstring): on a
BLAS build that sums differently the bit-for-bit assertions would fail while the kernels stay
within rounding (``EKF_FLOOR``). Fusion: the compiled kernel (testbench/evaluation/fusion_kernel.py)
equals the per-sample imufusion adapter bit for bit (the kernel itself: tests/test_fusion_kernel.py).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from filters import conventions as cv

ahrs = pytest.importorskip("ahrs")
pytest.importorskip("imufusion")

from testbench.application.config import config_from_table, read_toml  # noqa: E402
from testbench.core.paths import experiments_dir  # noqa: E402
from testbench.evaluation import peer_kernels  # noqa: E402
from testbench.evaluation.peers import AHRS_PEERS, PEERS, FrameMap, PeerFilter, run_ahrs  # noqa: E402
from testbench.simulation.simulator import measure, simulate_truth  # noqa: E402

DT = 0.05
EKF_FLOOR = 1e-12  # rounding-level agreement, asserted as well (it holds whatever the BLAS)
G = cv.STANDARD_GRAVITY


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


def assert_same(peer: str, got: tuple[np.ndarray, np.ndarray], ref: tuple[np.ndarray, np.ndarray]) -> None:
    (q, b), (q_ref, b_ref) = got, ref
    assert q.shape == q_ref.shape and b.shape == b_ref.shape
    assert np.abs(q - q_ref).max() <= EKF_FLOOR
    assert np.array_equal(q, q_ref), (peer, np.abs(q - q_ref).max())  # bit for bit
    assert np.array_equal(b, b_ref), (peer, np.abs(b - b_ref).max())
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
    assert_same(peer, got, run_ahrs(peer, gyro, accel, DT, q0=q0, implementation="ahrs"))


@pytest.mark.parametrize("peer", AHRS_PEERS)
def test_kernels_equal_ahrs_batch_mode(peer: str) -> None:
    """The kernels called directly against ahrs' own batch loop (``Q = Filter(gyr, acc, q0=).Q``),
    including the final Mahony bias ``b`` (no adapter on either side)."""
    gyro, accel = data("random")
    q0 = Rotation.random(random_state=2).as_quat()[[3, 0, 1, 2]]
    n = gyro.shape[0]
    q = np.empty((n, 4))
    q[0] = q0 / np.linalg.norm(q0)
    two = peer_kernels.POW_TWO
    if peer == "mahony":
        ref = ahrs.filters.Mahony(gyr=gyro, acc=accel, frequency=1 / DT, q0=q0)
        b = np.zeros(3)
        peer_kernels.mahony_imu(q[0], gyro, accel, b, 1.0, 0.3, DT, two, q, np.empty((n, 3)), 1)
        assert np.array_equal(b, ref.b)
    elif peer == "madgwick":
        ref = ahrs.filters.Madgwick(gyr=gyro, acc=accel, frequency=1 / DT, q0=q0)
        peer_kernels.madgwick_imu(q[0], gyro, accel, 0.033, DT, two, q, 1)
    else:
        ref = ahrs.filters.EKF(gyr=gyro, acc=accel, frequency=1 / DT, q0=q0)
        p = np.identity(4)
        peer_kernels.ekf_imu(q[0], gyro, accel, p, 0.3**2, 0.5**2, np.array([0.0, 0.0, 1.0]), DT, two, q, 1)
        assert np.array_equal(p, ref.P)
    assert np.array_equal(q, ref.Q)


def test_inv3_is_numpys_inv() -> None:
    """The EKF's 3x3 inverse against ``np.linalg.inv``, bit for bit, on random matrices that take
    every pivoting path of the LU (not only the near-diagonal S of the EKF)."""
    rng = np.random.default_rng(7)
    lu, piv, out = np.empty((3, 3)), np.zeros(3, dtype=np.int64), np.empty((3, 3))
    pivots = set()
    for _ in range(3000):
        s = rng.standard_normal((3, 3)) * rng.uniform(0.01, 100.0)
        peer_kernels.inv3(s, lu, piv, out)
        pivots.add(tuple(piv))
        assert np.array_equal(out, np.linalg.inv(s))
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


def test_comparison_detects_a_one_ulp_change() -> None:
    """The bit-for-bit comparison is not vacuous: a gain off by 1e-15 (relative) already fails it."""
    gyro, accel = data("swing")
    ref = run_ahrs("mahony", gyro, accel, DT, implementation="ahrs")
    off = run_ahrs("mahony", gyro, accel, DT, params={"k_P": 1.0 + 1e-15})
    assert not np.array_equal(off[0], ref[0]) and not np.array_equal(off[1], ref[1])
    ref_m = run_ahrs("madgwick", gyro, accel, DT, implementation="ahrs")
    assert not np.array_equal(
        run_ahrs("madgwick", gyro, accel, DT, params={"gain": 0.033 + 1e-17})[0], ref_m[0]
    )
    ref_e = run_ahrs("ekf", gyro, accel, DT, implementation="ahrs")
    off_e = run_ahrs("ekf", gyro, accel, DT, params={"noises": [0.3**2, 0.5**2 + 1e-16, 0.8**2]})  # 2 ulp
    assert not np.array_equal(off_e[0], ref_e[0])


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
    assert_same(peer, (got_q, got_b), run_ahrs(peer, gyro, accel, DT, implementation="ahrs"))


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
    assert_same(peer, got, run_ahrs(peer, gyro, accel, DT, params=params, implementation="ahrs"))
    default = run_ahrs(peer, gyro, accel, DT)
    assert not np.array_equal(got[0], default[0])  # the parameter reached the kernel


def test_ekf_enu_frame_and_negated_accel() -> None:
    """``frame='ENU'`` (a_ref = -z) with the gravity vector: the compiled EKF follows ahrs."""
    gyro, accel = data("swing")
    frames = FrameMap(ekf_frame="ENU")
    got = run_ahrs("ekf", gyro, -accel, DT, frames=frames)
    assert_same("ekf", got, run_ahrs("ekf", gyro, -accel, DT, frames=frames, implementation="ahrs"))


def test_unmodelled_state_falls_back_to_ahrs_and_bad_implementation() -> None:
    gyro, accel = data("random")
    f = PeerFilter("ekf", params={"P": np.identity(3)})  # not 4x4: the kernel does not model it
    with pytest.raises(ValueError):
        f.run_arrays(gyro, accel, DT)  # ahrs' own error
    assert f.implementation == "ahrs"
    with pytest.raises(ValueError, match="unknown implementation"):
        PeerFilter("mahony", implementation="numba")
