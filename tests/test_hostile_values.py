"""Hostile corpus of values and columns (issue 25, classes 2, 3, 8): exit 2 with one line where the
last round's corpus found exit 1 or a silent guess.

Recording cases run through every command that reads a user's recording (``process``, ``allan``);
config cases through ``simulate`` and ``run``. Each asserts exit 2, one stderr line naming the
problem and nothing written (the harness of :mod:`tests.test_hostile_cli`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from testbench.application.cli import main
from testbench.core.validate import is_number_text, parse_number
from testbench.recording.reader import read_run
from tests.ingest_bags import IMU_MSGDEF, imu_message, write_ros2_mcap
from tests.test_hostile_cli import (
    TINY,
    World,
    _craft,
    _edit,
    _zero_crcs,
    run_case,
)

RECORDING_COMMANDS = ["process", "allan"]


@pytest.fixture
def world(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> World:
    w = World(tmp_path)
    monkeypatch.chdir(w.cwd)
    return w


def _rows(n: int = 200, t0: str = "", gyro: str = "0.01,0.0,0.0", accel: str = "0.0,0.0,9.81") -> list[str]:
    return [f"{t0}{i * 0.01:.2f},{gyro},{accel}" for i in range(n)]


def _write_csv(w: World, header: str, rows: list[str], name: str = "rec.csv") -> Path:
    p = w.cfg / name
    p.write_text(header + "\n" + "\n".join(rows) + "\n")
    return p


H = "t,gx,gy,gz,ax,ay,az"


def _accel_1e308(w):
    rows = _rows()
    rows[5] = "0.05,0.01,0.0,0.0,1e308,0.0,9.81"
    return _write_csv(w, H, rows), []


def _time_1e18(w):
    return _write_csv(w, H, [f"{10**18 + i}.5,0.01,0,0,0,0,9.81" for i in range(200)]), []


def _furlong(w):
    return _write_csv(w, "t,gx [furlong],gy [furlong],gz [furlong],ax,ay,az", _rows()), []


def _partial_unit(w):
    return _write_csv(w, "t,gx [deg/s],gy,gz,ax,ay,az", _rows()), []


def _mixed_units(w):
    return _write_csv(w, "t,gx [deg/s],gy [rad/s],gz [rad/s],ax,ay,az", _rows()), []


def _gx_twice(w):
    return _write_csv(w, "t,gx,gx,gy,gz,ax,ay,az", [r.replace(",", ",0.01,", 1) for r in _rows()]), []


def _gx_and_gyro_x(w):
    return _write_csv(w, "t,gx,gyro_x,gy,gz,ax,ay,az", [r.replace(",", ",0.01,", 1) for r in _rows()]), []


def _units_twice(w):
    return _write_csv(w, H, _rows()), ["--units", "gyro=deg/s,gyro=rad/s"]


def _units_twice_repeated(w):
    return _write_csv(w, H, _rows()), ["--units", "gyro=deg/s", "--units", "gyro=rad/s"]


def _underscore_cell(w):
    rows = _rows()
    rows[3] = "0.03,1_0,0.0,0.0,0.0,0.0,9.81"
    return _write_csv(w, H, rows), []


def _underscore_time(w):
    rows = _rows()
    rows[3] = "0_0.03,0.01,0.0,0.0,0.0,0.0,9.81"
    return _write_csv(w, H, rows), []


def _ros_gyro_1e300(w):
    n = 100
    t = np.arange(n, dtype=np.int64) * 10_000_000 + 1_000_000_000
    gyro = np.zeros((n, 3))
    gyro[7, 1] = 1e300
    accel = np.tile([0.0, 0.0, 9.81], (n, 1))
    return write_ros2_mcap(w.cfg / "bag.mcap", t, gyro, accel), []


def _cdr_cut_short(w):
    """A ROS 2 MCAP whose CRCs are right but whose last Imu payload stops mid-message."""
    from mcap_ros2.writer import Writer

    p = w.cfg / "short.mcap"
    with p.open("wb") as fh:
        wr = Writer(fh)
        schema = wr.register_msgdef("sensor_msgs/msg/Imu", IMU_MSGDEF)
        for k in range(20):
            msg = imu_message(1_000_000_000 + k * 10_000_000, [0.0, 0.0, 0.01], [0.0, 0.0, 9.81])
            wr.write_message("/imu/data", schema, msg, log_time=k, publish_time=k)
        wr.finish()
    from mcap.reader import make_reader
    from mcap.writer import Writer as RawWriter

    with p.open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        items = list(reader.iter_messages())
    out = w.cfg / "cut.mcap"
    with out.open("wb") as fh:
        raw = RawWriter(fh)
        raw.start(profile="ros2", library="test")
        sch = next(iter(summary.schemas.values()))
        sid = raw.register_schema(sch.name, sch.encoding, sch.data)
        cid = raw.register_channel("/imu/data", "cdr", sid)
        for k, (_s, _c, m) in enumerate(items):
            data = m.data[:40] if k == len(items) - 1 else m.data
            raw.add_message(cid, log_time=m.log_time, data=data, publish_time=m.publish_time)
        raw.finish()
    p.unlink()
    return out, []


def _rate_vs_column(w):
    return _write_csv(w, H, _rows()), ["--rate", "50"]  # the column says 100 Hz


def _rate_inf(w):
    return _write_csv(w, H, _rows()), ["--rate", "inf"]


RECORDING_CASES = [
    ("--rate 50 over a 100 Hz time column", _rate_vs_column, "disagrees with the time column"),
    ("--rate inf", _rate_inf, "--rate: expected a rate"),
    ("CSV accel 1e308", _accel_1e308, "beyond any MEMS"),
    ("CSV time from 1e18 s", _time_1e18, "int64 nanosecond range"),
    ("ROS Imu gyro 1e300", _ros_gyro_1e300, "beyond any MEMS"),
    ("CDR payload cut short", _cdr_cut_short, "damaged"),
    ("unit gx [furlong]", _furlong, "unknown unit 'furlong'"),
    ("a unit on gx alone", _partial_unit, "but none on"),
    ("different units in one group", _mixed_units, "different units"),
    ("gx twice", _gx_twice, "both read as gx"),
    ("gx beside gyro_x", _gx_and_gyro_x, "both read as gx"),
    ("--units gyro twice", _units_twice, "given twice"),
    ("--units gyro twice, repeated option", _units_twice_repeated, "given twice"),
    ("1_0 in a cell", _underscore_cell, "'1_0' is not a number"),
    ("0_0.03 as a time", _underscore_time, "is not a time"),
]


@pytest.mark.parametrize("command", RECORDING_COMMANDS)
@pytest.mark.parametrize("name, make, fragment", RECORDING_CASES, ids=[c[0] for c in RECORDING_CASES])
def test_bad_recording_values_exit_2(world, capsys, command, name, make, fragment):
    path, extra = make(world)
    out = world.root / "out"
    run_case(world, capsys, [command, path, "--out", out, *extra], None, 2, fragment)
    assert not out.exists()


CONFIG_CASES = [
    ("gravity 1e-300", ("gravity_m_s2 = 9.80665", "gravity_m_s2 = 1e-300"), "simulation.gravity_m_s2"),
    (
        "gyro noise density 1e300",
        ('preset = "paper-3dm-e10a"', 'preset = "paper-3dm-e10a"\ngyro = {noise_density = 1e300}'),
        "imu.gyro.noise_density",
    ),
    (
        "accel noise density 1e300",
        ('preset = "paper-3dm-e10a"', 'preset = "paper-3dm-e10a"\naccel = {noise_density = 1e300}'),
        "imu.accel.noise_density",
    ),
    (
        "gyro bias 1e300",
        ('preset = "paper-3dm-e10a"', 'preset = "paper-3dm-e10a"\ngyro = {bias_mean = 1e300}'),
        "imu.gyro.bias_mean",
    ),
]


@pytest.mark.parametrize("command", ["simulate", "run"])
@pytest.mark.parametrize("name, edit, fragment", CONFIG_CASES, ids=[c[0] for c in CONFIG_CASES])
def test_bad_config_values_exit_2(world, capsys, command, name, edit, fragment):
    cfg = world.config(_edit(TINY, edit))
    out = world.root / ("o.mcap" if command == "simulate" else "od")
    run_case(world, capsys, [command, cfg, "--out", out], None, 2, fragment)


def test_suite_reference_not_toml(world, capsys):
    world.config()
    (world.cfg / "ref.toml").write_text("t,gx\n1,2\n")
    suite = world.config('[run]\nexperiments = ["tiny.toml"]\nreference = "ref.toml"\n', "suite.toml")
    run_case(world, capsys, ["run", suite, "--out", world.root / "od"], None, 2, "run.reference")


def test_map_duration_shorter_than_the_warm_up(world, capsys):
    argv = ["map", "--out", world.root / "om", "--duration", "2", "--seeds", "1", "--scales", "1"]
    run_case(world, capsys, argv, None, 2, "warm-up of 20 s")


def test_motion_csv_strict_numbers(world, capsys):
    (world.cfg / "m.csv").write_text("time_s,angle_deg\n0,0\n0.5,1_0\n1.0,0\n")
    text = _edit(TINY, ('profile = "swing"\namplitude_deg = 20.0\npeak_rate_deg_s = 5.0', ""))
    csv_profile = '[motion.main]\nprofile = "csv"\nfile = "m.csv"\ncolumn = "angle_deg"\n'
    text = _edit(text, ("[motion.main]\n", csv_profile))
    argv = ["simulate", world.config(text), "--out", world.root / "o.mcap"]
    run_case(world, capsys, argv, None, 2, "line 3")


KALIBR = """accelerometer_noise_density: 0.002
accelerometer_random_walk: 3.0e-05
gyroscope_noise_density: 0.0002
gyroscope_random_walk: 2.0e-06
rostopic: /imu0
update_rate: 200.0
"""


@pytest.mark.parametrize(
    "name, make, fragment",
    [
        ("1_0 in a value", lambda p: p.write_text(KALIBR.replace("200.0", "2_00.0")), "update_rate"),
        ("1_0 integer", lambda p: p.write_text(KALIBR.replace("200.0", "2_00")), "update_rate"),
        ("above the size cap", lambda p: p.write_text(KALIBR + "x: " + "a" * (1 << 20) + "\n"), "1 MiB"),
        ("a link to /dev/zero", lambda p: p.symlink_to("/dev/zero"), "not a regular file"),
    ],
    ids=lambda v: v if isinstance(v, str) else "",
)
def test_kalibr_yaml_strict(world, capsys, name, make, fragment):
    y = world.cfg / "imu.yaml"
    make(y)
    argv = ["simulate", world.config(), "--imu", y, "--out", world.root / "o.mcap"]
    run_case(world, capsys, argv, None, 2, fragment)


def test_kalibr_yaml_plain_numbers_still_read(world, capsys):
    y = world.cfg / "imu.yaml"
    y.write_text(KALIBR.replace("200.0", "1e2"))
    argv = ["simulate", world.config(), "--imu", y, "--out", world.root / "o.mcap", "--duration", "0.5"]
    run_case(world, capsys, argv, world.root / "o.mcap", 0)


@pytest.mark.parametrize("text", ["1", "-1.5", "1.", ".5", "1e-3", "+2E+10", "nan", "-inf", "Infinity"])
def test_strict_number_syntax_accepts(text):
    assert is_number_text(text)
    assert parse_number(text) == pytest.approx(float(text), nan_ok=True)


@pytest.mark.parametrize("text", ["1_0", " 1", "1 ", "1e", "0x10", "\u0661", "", "1,0", "--1", "inf1"])
def test_strict_number_syntax_refuses(text):
    assert not is_number_text(text)
    with pytest.raises(ValueError):
        parse_number(text)


# --------------------------------------------------------------------------------------------------
# Class 4: state that is re-validated before it is trusted


@pytest.fixture(scope="module")
def base_run(tmp_path_factory) -> Path:
    """One complete tiny run directory (as :func:`tests.test_hostile_cli.base_run`)."""
    d = tmp_path_factory.mktemp("base")
    cfg = d / "tiny.toml"
    cfg.write_text(TINY)
    assert main(["run", str(cfg), "--out", str(d / "run")]) == 0
    return d / "run"


def test_sweep_journal_of_random_bytes_is_recomputed(world, capsys):
    """A journal of random bytes: every line fails its checksum, the runs are recomputed (exit 0, one
    warning line), and nothing of it reaches sweep.csv (``read_journal``'s documented choice)."""
    out = world.root / "sw"
    out.mkdir()
    (out / "sweep.journal.jsonl").write_bytes(bytes(range(11, 256)) * 4)
    argv = ["sweep", world.config(), "--seeds", "1", "--workers", "1", "--out", out]
    err = run_case(world, capsys, argv, out, 0, "failed their checksum")
    assert "those runs are recomputed" in err
    assert (out / "sweep.csv").is_file() and not (out / "sweep.journal.jsonl").exists()


def test_rerun_of_a_file_without_crcs_warns_as_report_does(world, capsys, base_run):
    """Zeroed CRCs and an edited config: rerun cannot detect the edit, so it says so, as report does."""
    table = json.loads(read_run(base_run / "tiny.mcap").recording.metadata["config_json"])
    table["experiment"]["duration_s"] = 0.5  # the edit nothing can detect once the CRCs are gone
    edited = _craft(
        base_run / "tiny.mcap", world.cfg / "edited.mcap", metadata={"config_json": json.dumps(table)}
    )
    src = _zero_crcs(edited, world.cfg / "nocrc.mcap")
    out = world.cwd / "new.mcap"
    err = run_case(world, capsys, ["rerun", src, "--out", out], out, 0, "no CRC for: data section")
    assert "re-simulated from it is unchecked" in err
    rep = world.cwd / "rep"
    err_report = run_case(world, capsys, ["report", src, "--out", rep], rep, 0, "no CRC for: data section")
    note = "the file carries no CRC for: data section, summary"
    assert note in err and note in err_report


# --------------------------------------------------------------------------------------------------
# Class 4 (item 4): allan refuses a recording that is not static, by a stated test


def _imu_csv(w: World, gyro_z, name: str, rate: float = 100.0, seed: int = 3) -> Path:
    rng = np.random.default_rng(seed)
    n = len(gyro_z)
    g = rng.normal(0.0, 0.002, (n, 3))
    g[:, 2] += gyro_z
    a = rng.normal(0.0, 0.02, (n, 3)) + [0.0, 0.0, 9.81]
    rows = [",".join(repr(float(v)) for v in (k / rate, *g[k], *a[k])) for k in range(n)]
    return _write_csv(w, H, rows, name)


def test_allan_refuses_a_swinging_recording(world, capsys):
    t = np.arange(3000) / 100.0
    swing = np.radians(60.0) * np.cos(2 * np.pi * 0.1 * t)  # a 60 deg/s swing about the vertical
    path = _imu_csv(world, swing, "swing.csv")
    out = world.root / "al"
    err = run_case(world, capsys, ["allan", path, "--out", out], None, 2, "not a static recording")
    assert "gyro z" in err and "deg/s" in err


def test_allan_accepts_a_static_recording(world, capsys):
    path = _imu_csv(world, np.zeros(3000), "static.csv")
    out = world.root / "al"
    run_case(world, capsys, ["allan", path, "--out", out], out, 0)
    assert (out / "imu.toml").is_file()


def test_static_test_scales_with_the_noise():
    """A very noisy static sensor is not taken for a moving one (the tolerance adds 6 standard errors)."""
    from testbench.evaluation.allan import AllanError
    from testbench.evaluation.allan_static import check_static

    rng = np.random.default_rng(5)
    accel = rng.normal(0.0, 0.02, (4000, 3)) + [0.0, 0.0, 9.81]
    check_static(rng.normal(0.0, 0.5, (4000, 3)), accel, 100.0)  # 29 deg/s per sample, static
    drift = np.zeros((4000, 3))
    drift[2000:, 0] = np.radians(3.0)  # a 3 deg/s step in the mean: motion
    with pytest.raises(AllanError, match="gyro x"):
        check_static(drift + rng.normal(0.0, 0.002, (4000, 3)), accel, 100.0)


# --------------------------------------------------------------------------------------------------
# ROS Imu messages: REP 145 markers, one sensor per topic, unusable orientations stated


def _ros_bag(w: World, edit, n: int = 120) -> Path:
    from mcap_ros2.writer import Writer

    p = w.cfg / "rep145.mcap"
    with p.open("wb") as fh:
        wr = Writer(fh)
        schema = wr.register_msgdef("sensor_msgs/msg/Imu", IMU_MSGDEF)
        for k in range(n):
            t = 1_000_000_000 + k * 10_000_000
            msg = imu_message(t, [0.0, 0.0, 0.01], [0.0, 0.0, 9.81], [1, 0, 0, 0])
            edit(k, msg)
            wr.write_message("/imu/data", schema, msg, log_time=k, publish_time=k)
        wr.finish()
    return p


def _no_rate(k, msg):
    msg["angular_velocity_covariance"] = [-1.0] + [0.0] * 8


def _no_accel_in_one(k, msg):
    if k == 40:
        msg["linear_acceleration_covariance"] = [-1.0] + [0.0] * 8


def _two_frames(k, msg):
    msg["header"]["frame_id"] = "imu_a" if k % 2 else "imu_b"


@pytest.mark.parametrize("command", RECORDING_COMMANDS)
@pytest.mark.parametrize(
    "edit, fragment",
    [
        (_no_rate, "REP 145"),
        (_no_accel_in_one, "linear_acceleration as absent"),
        (_two_frames, "2 frame_ids"),
    ],
    ids=["angular_velocity_covariance -1", "one linear_acceleration_covariance -1", "two frame_ids"],
)
def test_ros_imu_markers_refused(world, capsys, command, edit, fragment):
    bag = _ros_bag(world, edit)
    run_case(world, capsys, [command, bag, "--out", world.root / "o"], None, 2, fragment)


def test_nan_orientations_with_covariance_0_are_stated(world, capsys):
    def nan_some(k, msg):
        if k % 3 == 0:
            msg["orientation"] = {"x": float("nan"), "y": 0.0, "z": 0.0, "w": float("nan")}

    bag = _ros_bag(world, nan_some)
    out = world.root / "o"
    argv = ["process", bag, "--out", out, "--warmup", "0.1", "--reference", "none"]
    run_case(world, capsys, argv, out, 0)
    text = capsys.readouterr().out
    assert "40 of 120 Imu orientations are NaN" in (out / "report.md").read_text() + text


# --------------------------------------------------------------------------------------------------
# Drive signals the physics cannot represent (item 8): Nyquist of the physics rate

VIBRATION = (Path(__file__).resolve().parent.parent / "experiments" / "vibration.toml").read_text()


@pytest.mark.parametrize(
    "edit, fragment",
    [
        (("f_stop_hz = 40.0", "f_stop_hz = 1e6"), "excitation[0].f_stop_hz"),
        (("band_hz = [8.0, 40.0]", "band_hz = [8.0, 600.0]"), "excitation[1].band_hz"),
        (("duration_s = 0.004", "duration_s = 0.001"), "excitation[2].duration_s"),
        (("natural_frequency_hz = 25.0", "natural_frequency_hz = 900.0"), "natural_frequency_hz"),
    ],
    ids=["sweep to 1 MHz", "random band to 600 Hz", "1 ms shock at 1 kHz", "mount at 900 Hz"],
)
def test_shaker_drive_above_nyquist(world, capsys, edit, fragment):
    cfg = world.config(_edit(VIBRATION, edit), "vib.toml")
    run_case(world, capsys, ["simulate", cfg, "--out", world.root / "o.mcap"], None, 2, fragment)


@pytest.mark.parametrize("command", RECORDING_COMMANDS)
def test_csv_recording_size_cap(world, capsys, command):
    """A CSV recording above 512 MiB is refused unread (a sparse file: nothing is written to disk)."""
    from testbench.recording.ingest_csv import MAX_CSV_BYTES

    p = world.cfg / "huge.csv"
    with p.open("wb") as fh:
        fh.write((H + "\n").encode())
        fh.truncate(MAX_CSV_BYTES + 1)
    run_case(world, capsys, [command, p, "--out", world.root / "o"], None, 2, "larger than 512 MiB")
