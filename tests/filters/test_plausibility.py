"""filters.plausibility and filters.ranges on channels made from the physics they check.

A quasi-steady lane change of 20 m/s is written down directly (no plant): yaw rate r(t), steer
delta = r (L + K u^2) / u (understeer K), lateral acceleration u r (1 + roll gain), roll rate the
derivative of phi = k a_y, wheel speeds u / R. Each mistake of a test day is then made on it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from filters import plausibility as P
from filters.layout import CANONICAL_CHANNELS
from filters.ranges import PHYSICAL_RANGES, outside_range

RATE_HZ = 100.0
WHEELBASE_M = 3.7
RADIUS_M = 0.5
U_M_S = 20.0


def lane_change(seconds: float = 6.0, seed: int = 3) -> dict[str, np.ndarray]:
    t = np.arange(0.0, seconds, 1.0 / RATE_HZ)
    rng = np.random.default_rng(seed)
    r = 0.12 * np.sin(2 * np.pi * 0.35 * t) * np.exp(-((t - 3.0) / 2.0) ** 2)
    u = np.full(t.shape, U_M_S)
    a = 1.08 * u * r
    phi = 0.007 * a                                   # 4 deg/g roll gradient
    ch = {
        "speed": u + rng.normal(0, 0.02, t.size),
        "steer": r * (WHEELBASE_M + 0.004 * U_M_S ** 2) / u + rng.normal(0, 3e-4, t.size),
        "tractor_yaw_rate": r + rng.normal(0, 0.004, t.size),
        "tractor_lat_accel": a + rng.normal(0, 0.3, t.size),
        "tractor_roll_rate": np.gradient(phi, 1 / RATE_HZ) + rng.normal(0, 0.005, t.size),
        "trailer_yaw_rate": np.interp(t - 0.3, t, r) + rng.normal(0, 0.003, t.size),
        "trailer_lat_accel": np.interp(t - 0.3, t, a) + rng.normal(0, 0.22, t.size),
        "trailer_roll_rate": np.gradient(np.interp(t - 0.3, t, 1.5 * phi), 1 / RATE_HZ) + rng.normal(0, 0.007, t.size),
    }
    for name in ("wheel_speed_1fl", "wheel_speed_1fr", "wheel_speed_2rl"):
        ch[name] = u / RADIUS_M + rng.normal(0, 0.05, t.size)
    return {"time_s": t, **ch}


def data(channels: dict[str, np.ndarray], **kw) -> P.LogData:
    channels = dict(channels)
    t = channels.pop("time_s")
    return P.LogData(t, channels, WHEELBASE_M, RADIUS_M, **kw)


def findings(channels, **kw) -> list[P.Finding]:
    return P.findings_of(P.pre_estimation_checks(data(channels, **kw)))


def test_the_clean_manoeuvre_gives_no_finding_and_every_check_runs():
    results = P.pre_estimation_checks(data(_with_wheel_yaw(lane_change())))
    assert P.findings_of(results) == []
    status = {r.name: r.status for r in results}
    assert set(status.values()) == {"ok"}, status
    tractor = next(r for r in results if r.name == "lat_accel_vs_yaw.tractor")
    assert tractor.numbers["slope"] == pytest.approx(1.08, abs=0.1)


@pytest.mark.parametrize("channel, fix", [
    ("tractor_yaw_rate", "set invert = true for tractor_yaw_rate"),
    ("tractor_lat_accel", "set invert = true for tractor_lat_accel"),
    ("steer", "set invert = true for steer"),
    ("trailer_yaw_rate", "set invert = true for trailer_yaw_rate"),
    ("trailer_lat_accel", "set invert = true for trailer_lat_accel"),
    ("tractor_roll_rate", "set invert = true for tractor_roll_rate"),
    ("trailer_roll_rate", "set invert = true for trailer_roll_rate"),
])
def test_one_inverted_channel_is_named_alone(channel, fix):
    ch = lane_change()
    ch[channel] = -ch[channel]
    found = findings(ch)
    assert [f.channel for f in found] == [channel], [f.text() for f in found]
    assert fix in found[0].fix


def test_an_already_inverted_channel_is_told_to_drop_its_invert():
    ch = lane_change()
    ch["tractor_yaw_rate"] = -ch["tractor_yaw_rate"]
    found = findings(ch, inverted={"tractor_yaw_rate": True})
    assert found[0].fix.startswith("remove invert = true from tractor_yaw_rate")


def test_inverting_the_tractor_yaw_rate_and_the_trailer_too_names_both():
    ch = lane_change()
    ch["tractor_yaw_rate"] = -ch["tractor_yaw_rate"]
    ch["trailer_yaw_rate"] = -ch["trailer_yaw_rate"]
    assert sorted(f.channel for f in findings(ch)) == ["tractor_yaw_rate", "trailer_yaw_rate"]


def test_speed_in_kmh_read_as_m_s_names_speed():
    ch = lane_change()
    ch["speed"] = ch["speed"] * 3.6
    found = findings(ch)
    assert "speed" in [f.channel for f in found], [f.text() for f in found]
    slip = next(f for f in found if f.check == "wheel_slip")
    assert "km/h read as m/s" in slip.message and 'unit = "km/h"' in slip.fix


def test_speed_in_kmh_is_named_on_a_sliding_manoeuvre_too():
    # a sliding low-mu lane change: a_y / (u r) is 0.66-0.7 (the u beta' term, docs/checks.md), so with
    # the speed 3.6 x too large the accelerometer's slope (0.19) and the wheels' ratio (0.28) differ by
    # more than the clean 1.0-1.08 would give; the speed is still the one channel that explains both
    # (benchmarks/checks.py's ASD lane change named the wheels and the accelerometer instead)
    ch = lane_change()
    r = ch["tractor_yaw_rate"]
    ch["tractor_lat_accel"] = 0.68 * U_M_S * r + np.random.default_rng(5).normal(0, 0.3, r.size)
    ch["speed"] = ch["speed"] * 3.6
    found = findings(ch)
    assert [f.channel for f in found] == ["speed"], [f.text() for f in found]


@pytest.mark.parametrize("factor, mixup", [(3.6, "km/h read as m/s"), (2 * math.pi / 60, "rad/s read as rpm")])
def test_wheel_speeds_in_the_wrong_unit_name_the_wheels(factor, mixup):
    ch = lane_change()
    for name in ("wheel_speed_1fl", "wheel_speed_1fr", "wheel_speed_2rl"):
        ch[name] = ch[name] * factor
    found = [f for f in findings(ch) if f.check == "wheel_slip"]
    assert len(found) == 1 and found[0].channel == "wheel_speed" and mixup in found[0].message


@pytest.mark.parametrize("factor", [1 / 9.80665, 180 / math.pi])
def test_a_lateral_acceleration_in_the_wrong_unit_is_a_scale_finding(factor):
    ch = lane_change()
    ch["tractor_lat_accel"] = ch["tractor_lat_accel"] * factor
    found = findings(ch)
    assert [f.channel for f in found] == ["tractor_lat_accel"] and "expected 0.35-2" in found[0].message


@pytest.mark.parametrize("factor, hint", [(180 / math.pi, "deg read as rad"), (16.0, "without its ratio"),
                                          (math.pi / 180, "rad read as deg")])
def test_a_steer_in_the_wrong_unit_or_without_its_ratio_is_a_scale_finding(factor, hint):
    ch = lane_change()
    ch["steer"] = ch["steer"] * factor
    found = findings(ch)
    assert [f.channel for f in found] == ["steer"], [f.text() for f in found]
    assert "out of scale" in found[0].message and hint in found[0].message
    assert "scale of steer" in found[0].fix


def test_a_steer_scale_is_not_blamed_when_the_speed_is_wrong():
    ch = lane_change()
    ch["speed"] = ch["speed"] * 3.6 * 2        # u r and u delta / L both off: the speed, not the steer
    assert "steer" not in [f.channel for f in findings(ch)]


@pytest.mark.parametrize("channel, factor, mixup", [
    ("trailer_yaw_rate", 180 / math.pi, "deg/s read as rad/s?"),
    ("trailer_yaw_rate", math.pi / 180, "rad/s read as deg/s?"),
    ("trailer_lat_accel", 1 / 9.80665, "g read as m/s^2?"),
    ("trailer_lat_accel", 9.80665, "m/s^2 read as g?"),
])
def test_a_trailer_channel_in_the_wrong_unit_is_a_scale_finding(channel, factor, mixup):
    ch = lane_change()
    ch[channel] = ch[channel] * factor
    found = findings(ch)
    assert [f.channel for f in found] == [channel], [f.text() for f in found]
    assert "expected 0.2-5" in found[0].message and mixup in found[0].message


def test_a_trailer_is_not_blamed_for_a_tractor_yaw_rate_in_the_wrong_unit():
    ch = lane_change()
    ch["tractor_yaw_rate"] = ch["tractor_yaw_rate"] * 180 / math.pi
    assert not any(f.channel.startswith("trailer") for f in findings(ch))


def test_a_signal_that_follows_nothing_is_found():
    ch = lane_change()
    rng = np.random.default_rng(0)
    ch["tractor_lat_accel"] = rng.normal(0, 3.0, ch["time_s"].size)       # garbage of the right size
    found = findings(ch)
    assert any(f.channel == "tractor_lat_accel" and "does not follow" in f.message for f in found)


def test_straight_driving_is_not_applicable_never_a_finding():
    ch = lane_change()
    for name in ("steer", "tractor_yaw_rate", "tractor_lat_accel", "trailer_yaw_rate", "trailer_lat_accel",
                 "tractor_roll_rate", "trailer_roll_rate"):
        ch[name] = ch[name] * 0.01
    ch["tractor_yaw_rate"] = -ch["tractor_yaw_rate"]                         # sign unknowable without turning
    results = P.pre_estimation_checks(data(ch))
    assert P.findings_of(results) == []
    assert {r.name: r.status for r in results}["yaw_vs_steer"] == "not applicable"


def test_coverage_finds_a_channel_that_stops_and_a_long_gap():
    ch = lane_change()
    t = ch["time_s"]
    ch["speed"] = np.where(t > 1.0, np.nan, ch["speed"])
    ch["trailer_yaw_rate"] = np.where((t > 2.0) & (t < 3.5), np.nan, ch["trailer_yaw_rate"])
    result = P.coverage_check(data(ch))
    messages = {f.channel: f.message for f in result.findings}
    assert messages["speed"].startswith("speed stops at 1.00 s") and "covers 17%" in messages["speed"]
    assert messages["trailer_yaw_rate"].startswith("trailer_yaw_rate has a 1.49 s gap")
    assert result.numbers["channels"]["tractor_yaw_rate"]["covered"] == 1.0
    # the same channel inside a window it covers is fine
    assert P.coverage_check(data(ch, window_s=(0.0, 0.9))).findings == []


def test_coverage_finds_a_log_that_ends_before_its_manoeuvre_window():
    ch = lane_change(seconds=3.0)                       # a 6 s manoeuvre whose log was cut at 3 s
    found = P.coverage_check(data(ch, window_s=(0.0, 6.0))).findings
    assert [f.channel for f in found] == ["log"], [f.text() for f in found]
    assert found[0].message.startswith("the log covers only 0.00-2.99 s of its manoeuvre's window [0, 6] s (50%)")
    # a window the log covers, or misses by a sample, is fine
    assert P.coverage_check(data(ch, window_s=(0.5, 2.5))).findings == []
    assert P.coverage_check(data(ch, window_s=(0.0, 3.0))).findings == []


def _sideslips(seed: int = 4) -> tuple[np.ndarray, dict[str, np.ndarray], np.ndarray]:
    """A lane change's sideslip (0.5 deg) with 0.07 deg of reference noise, and two observers' estimates."""
    t = np.arange(0.0, 6.0, 1.0 / RATE_HZ)
    rng = np.random.default_rng(seed)
    beta = np.radians(0.5) * np.sin(2 * np.pi * 0.35 * t) * np.exp(-((t - 3.0) / 2.0) ** 2)
    ref = beta + rng.normal(0, np.radians(0.07), t.size)
    estimates = {"kf": 0.8 * beta, "laukf": np.interp(t - 0.1, t, beta)}
    return ref, estimates, np.ones(t.size, dtype=bool)


def test_an_inverted_reference_is_named_with_its_fix():
    ref, estimates, valid = _sideslips()
    assert P.reference_sign_check(ref, estimates, valid, RATE_HZ, "lateral_speed").findings == []
    result = P.reference_sign_check(-ref, estimates, valid, RATE_HZ, "lateral_speed")
    assert [f.channel for f in result.findings] == ["lateral_speed"]
    assert "lateral_speed looks inverted" in result.findings[0].message
    assert result.findings[0].fix.startswith("set invert = true for lateral_speed")
    already = P.reference_sign_check(-ref, estimates, valid, RATE_HZ, "sideslip", {"sideslip": True})
    assert already.findings[0].fix.startswith("remove invert = true from sideslip")


@pytest.mark.parametrize("factor, hint", [(180 / math.pi, "deg read as rad"), (math.pi / 180, "rad read as deg")])
def test_a_measured_sideslip_in_the_wrong_unit_is_a_scale_finding(factor, hint):
    ref, estimates, valid = _sideslips()
    result = P.reference_sign_check(ref * factor, estimates, valid, RATE_HZ, "sideslip")
    assert [f.channel for f in result.findings] == ["sideslip"], [f.text() for f in result.findings]
    assert "sideslip is out of scale" in result.findings[0].message and hint in result.findings[0].message
    assert 'unit = "deg"' in result.findings[0].fix
    # a reference the observers track at half or twice its size is no unit mix-up
    for fine in (0.5, 2.0):
        assert P.reference_sign_check(ref * fine, estimates, valid, RATE_HZ, "sideslip").findings == []


def test_a_lateral_speed_in_kmh_read_as_m_s_is_named_with_its_factor():
    # before: no finding (median slope 0.27 was inside 0.1-10): an INS/Correvit lateral speed in km/h
    # made the reference 3.6 x too large and every RMS ~1.2 deg on the simulated lane change
    ref, estimates, valid = _sideslips()
    result = P.reference_sign_check(ref * 3.6, estimates, valid, RATE_HZ, "lateral_speed")
    assert [f.channel for f in result.findings] == ["lateral_speed"], [f.text() for f in result.findings]
    assert "km/h read as m/s" in result.findings[0].message and 'unit = "km/h"' in result.findings[0].fix
    assert P.reference_sign_check(ref, estimates, valid, RATE_HZ, "lateral_speed").findings == []


def test_a_reference_that_follows_no_observer_is_found():
    ref, estimates, valid = _sideslips()
    rng = np.random.default_rng(1)
    unrelated = np.radians(0.5) * np.sin(2 * np.pi * 1.7 * np.arange(ref.size) / RATE_HZ + rng.uniform(0, 6))
    result = P.reference_sign_check(unrelated, estimates, valid, RATE_HZ, "lateral_speed")
    assert [f.channel for f in result.findings] == ["lateral_speed"], [f.text() for f in result.findings]
    assert "follows none of the observers' estimates" in result.findings[0].message


def test_the_reference_sign_needs_two_observers_sideslip_and_no_earlier_finding():
    ref, estimates, valid = _sideslips()
    one = P.reference_sign_check(-ref, {"kf": estimates["kf"]}, valid, RATE_HZ, "lateral_speed")
    assert one.status == "not applicable" and not one.findings          # one observer may fail alone
    mixed = P.reference_sign_check(-ref, {**estimates, "fukf": -estimates["kf"]}, valid, RATE_HZ, "lateral_speed")
    assert not mixed.findings                                            # one observer agrees with it
    straight = P.reference_sign_check(-ref * 0.01, {k: v * 0.01 for k, v in estimates.items()}, valid, RATE_HZ,
                                      "lateral_speed")
    assert straight.status == "not applicable" and not straight.findings
    after = P.reference_sign_check(-ref, estimates, valid, RATE_HZ, "lateral_speed", earlier_findings=1)
    assert after.status == "not applicable" and not after.findings
    assert P.reference_sign_check(-ref, estimates, valid, RATE_HZ, "").status == "not applicable"


def test_range_findings_say_what_was_dropped():
    dropped = {"samples": 1, "of": 600, "largest_abs": 1e30, "low": -5.0, "high": 5.0, "unit": "rad/s"}
    result = P.range_check(data(lane_change(), out_of_range={"tractor_yaw_rate": dropped}))
    assert result.status == "finding"
    assert result.findings[0].message.startswith("tractor_yaw_rate: 1 of 600 samples outside the physical range [-5, 5] rad/s")


def test_nis_finding_only_when_no_observer_fits():
    diag = lambda nis: {"nis_mean": nis, "steps": 100, "channels_used": ["tractor_yaw_rate", "tractor_lat_accel"],
                        "skipped_by_channel": {"tractor_yaw_rate": 0, "tractor_lat_accel": 50}}
    ok = P.nis_check({"kf": diag(40.0), "laukf": diag(2.0)})            # one model at its limits
    assert ok.status == "ok" and ok.numbers["observers"]["kf"]["measurements_per_update"] == 1.5
    bad = P.nis_check({"kf": diag(5.7e5), "laukf": diag(4e4)})
    assert bad.status == "finding" and "lowest NIS: laukf 4e+04 for 1.5 measurements" in bad.findings[0].message
    assert P.nis_check({"kf": {"nis_mean": None, "steps": 0}}).status == "not applicable"
    # the innovation gate caps NIS: a large share of gated rows in every observer says the same
    gated = lambda share: {**diag(3.0), "gated_measurements": int(share * 150)}
    assert P.nis_check({"kf": gated(0.3), "laukf": gated(0.25)}).status == "finding"
    assert P.nis_check({"kf": gated(0.3), "laukf": gated(0.0)}).status == "ok"


def test_the_summary_section_lists_every_check_with_numbers():
    ch = lane_change()
    ch["tractor_yaw_rate"] = -ch["tractor_yaw_rate"]
    section = P.checks_summary(P.pre_estimation_checks(data(ch)))
    assert section["findings"] == 1 and section["messages"][0].startswith("tractor_yaw_rate looks inverted")
    names = [c["name"] for c in section["checks"]]
    assert names[:3] == ["range", "coverage", "lat_accel_vs_yaw.tractor"] and "wheel_slip" in names
    assert all("status" in c and "numbers" in c for c in section["checks"])


def test_every_canonical_channel_has_a_physical_range_in_its_si_unit():
    assert set(PHYSICAL_RANGES) == set(CANONICAL_CHANNELS)
    for name, rng in PHYSICAL_RANGES.items():
        assert rng.unit == CANONICAL_CHANNELS[name] and rng.low < 0 < rng.high and rng.why


def test_outside_range_flags_impossible_values_never_missing_ones():
    values = np.array([0.1, np.nan, 1e30, -np.inf, 4.99, -5.01])
    assert outside_range("tractor_yaw_rate", values).tolist() == [False, False, True, True, False, True]
    # what a vehicle does stays inside, with margin: an HGV at 90 km/h, a car spinning, 1.5 g
    assert not outside_range("speed", np.array([25.0, -5.0])).any()
    assert not outside_range("tractor_yaw_rate", np.array([2.5])).any()
    assert not outside_range("tractor_lat_accel", np.array([1.5 * 9.81])).any()


# -- real logs (tests/conftest.py: skipped cleanly without the real third-party logs) ----------------------
OBD_TOML = """[channels]
speed = { column = "speedo_obd", unit = "km/h" }
steer = { column = "SW_pos_obd", unit = "deg", scale = 0.0625 }
tractor_yaw_rate = { column = "yaw_rate", unit = "deg/s" }
tractor_lat_accel = { column = "LatAcc_obd", unit = "m/s^2"%s }
wheel_speed_1fl = { column = "VelFL_obd", unit = "km/h" }
wheel_speed_1fr = { column = "VelFR_obd", unit = "km/h" }
wheel_speed_1rl = { column = "VelRL_obd", unit = "km/h" }
wheel_speed_1rr = { column = "VelRR_obd", unit = "km/h" }
"""
CAR_WHEELBASE_M = 2.8      # a mid-size passenger car; only the excitation threshold depends on it


def _obd(realdata, tmp_path, invert_accel: bool):
    from formats.config import load_config
    from formats.importer import import_log

    (tmp_path / "sideslip.toml").write_text(OBD_TOML % (", invert = true" if invert_accel else ""))
    config = load_config(tmp_path / "sideslip.toml")
    log = import_log(realdata / "uahl-revsted/OBD_Sample.csv", config, wheel_radius_m=0.3)
    return P.LogData(log.time_s, log.channels, CAR_WHEELBASE_M, 0.3, out_of_range=log.stats["out_of_range"],
                     inverted={c: s.invert for c, s in config.channels.items()})


def test_real_cornering_car_log_gives_no_finding_when_mapped_right(realdata, tmp_path):
    """UAHL ReV-StED OBD sample: a real 50 Hz cornering manoeuvre (yaw rate to -37 deg/s). Its
    on-board lateral acceleration is positive to the right (SOURCE.md gives no sign; the checks
    found it): mapped with invert, every applicable check is ok."""
    results = P.pre_estimation_checks(_obd(realdata, tmp_path, invert_accel=True))
    assert P.findings_of(results) == []
    status = {r.name: r for r in results}
    for name in ("lat_accel_vs_yaw.tractor", "yaw_vs_steer", "wheel_slip", "coverage", "range"):
        assert status[name].status == "ok", name
    assert status["lat_accel_vs_yaw.tractor"].numbers["correlation"] > 0.9
    assert status["yaw_vs_steer"].numbers["correlation"] > 0.9
    # the speedometer reads high (by regulation): a few per cent of apparent slip, far from 0.25
    assert all(0.0 < s < 0.1 for s in status["wheel_slip"].numbers["median_slip"].values())


def test_real_log_with_its_accelerometer_sign_missed_is_named(realdata, tmp_path):
    found = P.findings_of(P.pre_estimation_checks(_obd(realdata, tmp_path, invert_accel=False)))
    assert [f.channel for f in found] == ["tractor_lat_accel"]
    assert found[0].fix.startswith("set invert = true for tractor_lat_accel")


def test_real_highway_minute_gives_no_finding(realdata):
    """comma2k19 RAV4, 60 s of highway: too straight for the sign checks (not applicable), wheel
    slips and the roll check apply and pass. Phone IMU axes forward, right, down -> ISO 8855."""
    base = realdata / "comma2k19/b0c9d2329ad1606b_2018-08-02--08-34-47/40/processed_log"
    load = lambda p: np.load(base / p, allow_pickle=False)
    series = {"speed": ("CAN/speed", lambda v: v[:, 0]), "steer": ("CAN/steering_angle", lambda v: np.radians(np.ravel(v)) / 14.3),
              "tractor_lat_accel": ("IMU/accelerometer", lambda v: -v[:, 1]),
              "tractor_yaw_rate": ("IMU/gyro", lambda v: -v[:, 2]), "tractor_roll_rate": ("IMU/gyro", lambda v: v[:, 0])}
    series.update({f"wheel_speed_{n}": ("CAN/wheel_speed", lambda v, i=i: v[:, i] / 0.35)
                   for i, n in enumerate(("1fl", "1fr", "1rl", "1rr"))})
    raw = {name: (load(f"{path}/t"), how(load(f"{path}/value"))) for name, (path, how) in series.items()}
    t0 = max(t[0] for t, _v in raw.values())
    t1 = min(t[-1] for t, _v in raw.values())
    grid = np.arange(0.0, t1 - t0, 0.01)
    channels = {name: np.interp(grid + t0, t, v) for name, (t, v) in raw.items()}
    results = P.pre_estimation_checks(P.LogData(grid, channels, 2.66, 0.35))
    assert P.findings_of(results) == []
    status = {r.name: r.status for r in results}
    assert status["wheel_slip"] == status["roll_vs_lat_accel.tractor"] == "ok"
    assert status["yaw_vs_steer"] == "not applicable"


def _b_double(seed: int = 3) -> dict[str, np.ndarray]:
    """The lane change with a third unit following the second 0.3 s later (a B-trailer)."""
    ch = lane_change(seed=seed)
    t = ch["time_s"]
    rng = np.random.default_rng(seed + 1)
    for kind, sigma in (("yaw_rate", 0.003), ("lat_accel", 0.22), ("roll_rate", 0.007)):
        ch[f"trailer2_{kind}"] = np.interp(t - 0.3, t, ch[f"trailer_{kind}"]) + rng.normal(0, sigma, t.size)
    ch["wheel_speed_3ml"] = ch.pop("wheel_speed_2rl")   # a wheel of another layout's axle
    return ch


def test_a_third_unit_is_checked_against_the_one_ahead():
    clean = P.pre_estimation_checks(data(_b_double(), unit_prefixes=("tractor", "trailer", "trailer2")))
    status = {r.name: r.status for r in clean}
    assert P.findings_of(clean) == []
    assert status["trailer2_yaw_vs_trailer_yaw"] == status["lat_accel_vs_yaw.trailer2"] == "ok", status
    assert status["roll_vs_lat_accel.trailer2"] == status["wheel_slip"] == "ok", status
    wrong = _b_double()
    wrong["trailer2_yaw_rate"] = -wrong["trailer2_yaw_rate"]
    found = P.findings_of(P.pre_estimation_checks(data(wrong, unit_prefixes=("tractor", "trailer", "trailer2"))))
    assert [(f.check, f.channel) for f in found] == [("trailer2_yaw_vs_trailer_yaw", "trailer2_yaw_rate")]
    assert "set invert = true for trailer2_yaw_rate" in found[0].fix


def test_a_single_unit_has_no_follower_checks_and_no_tyre_no_slip_check():
    ch = lane_change()
    results = P.pre_estimation_checks(P.LogData(ch.pop("time_s"), ch, WHEELBASE_M, None, unit_prefixes=("tractor",)))
    names = [r.name for r in results]
    assert not any("trailer" in n for n in names)
    assert {r.name: r.status for r in results}["wheel_slip"] == "not applicable"


def test_unit1_wheelbase_from_steered_axles_to_the_rear_group():
    from pathlib import Path

    from filters.vehicle import load_vehicle

    examples = Path(__file__).resolve().parents[2] / "examples"
    paper = load_vehicle(examples / "vehicle.toml")
    assert P.unit1_wheelbase_m(paper) == pytest.approx(1.3 + 2.4)         # l1f + l1r
    six_by_four = load_vehicle(examples / "vehicles" / "tractor-6x4-tandem.toml")
    axles = six_by_four.units[0].axles
    assert P.unit1_wheelbase_m(six_by_four) == pytest.approx(axles[0].x - (axles[1].x + axles[2].x) / 2)


def braking(seconds: float = 6.0, brake_from_s: float = 0.0, decel_m_s2: float = 2.0) -> dict[str, np.ndarray]:
    """The lane change with the speed falling at decel_m_s2 from brake_from_s on and the wheels of
    the braked axles locking half of the way (omega R = 0.5 u) while it does, as under ASD at low mu."""
    ch = lane_change(seconds)
    t = ch["time_s"]
    u = U_M_S - decel_m_s2 * np.clip(t - brake_from_s, 0.0, None)
    ch["speed"] = u
    braked = t >= brake_from_s
    for name in ("wheel_speed_1fl", "wheel_speed_1fr", "wheel_speed_2rl"):
        ch[name] = np.where(braked, 0.5, 1.0) * u / RADIUS_M
    return ch


def test_wheels_locking_under_hard_braking_are_not_blamed_on_units():
    # before: "wheel_speed_...: median omega R / u 0.5 (slip 0.50, expected within +-0.25)": check the unit
    results = {r.name: r for r in P.pre_estimation_checks(data(braking()))}
    assert results["wheel_slip"].status == "not applicable", results["wheel_slip"].findings
    assert "braking" in results["wheel_slip"].reason


def test_wheel_speeds_in_the_wrong_unit_are_still_found_on_a_log_that_brakes_later():
    ch = braking(brake_from_s=3.0)
    for name in ("wheel_speed_1fl", "wheel_speed_1fr", "wheel_speed_2rl"):
        ch[name] = ch[name] * 3.6
    found = [f for f in findings(ch) if f.check == "wheel_slip"]
    assert len(found) == 1 and "km/h read as m/s" in found[0].message, [f.text() for f in found]


def plough(seconds: float = 6.0) -> dict[str, np.ndarray]:
    """The driver winds on 23 deg of lock in 2 s at 20 m/s on a slippery road: the yaw rate follows
    the first degree of steer linearly, then falls to a quarter of its peak as the front tyres slide
    (a vehicle at the limit, the lateral acceleration below 2 m/s^2 throughout; steer in rad, right)."""
    ch = lane_change(seconds)
    t = ch["time_s"]
    rng = np.random.default_rng(5)
    delta = 0.4 * np.clip((t - 1.0) / 2.0, 0.0, 1.0)
    linear = U_M_S * delta / (WHEELBASE_M + 0.004 * U_M_S ** 2)
    peak = 0.085
    t_peak = 1.0 + 2.0 * peak / linear.max()
    r = np.minimum(linear, peak * np.exp(-(t - t_peak) / 1.5).clip(0.25, 1.0))
    ch["steer"] = delta + rng.normal(0, 3e-4, t.size)
    ch["tractor_yaw_rate"] = r + rng.normal(0, 0.004, t.size)
    ch["tractor_lat_accel"] = U_M_S * r + rng.normal(0, 0.3, t.size)
    ch["trailer_yaw_rate"] = np.interp(t - 0.3, t, r) + rng.normal(0, 0.003, t.size)
    ch["trailer_lat_accel"] = np.interp(t - 0.3, t, U_M_S * r) + rng.normal(0, 0.22, t.size)
    return ch


def test_a_vehicle_at_the_limit_is_not_told_its_steer_is_in_deg():
    # before: "steer is out of scale ... a steer in deg read as rad (a factor 57)?" on a right steer
    ch = plough()
    results = {r.name: r for r in P.pre_estimation_checks(data(ch))}
    yaw_steer = results["yaw_vs_steer"]
    assert yaw_steer.numbers["slope"] < P.STEER_SCALE_RANGE[0]        # the tyres saturated: a small slope
    assert not yaw_steer.findings, [f.text() for f in yaw_steer.findings]



def frozen(values: np.ndarray, t: np.ndarray, start_s: float, end_s: float) -> np.ndarray:
    """``values`` repeating the sample at ``start_s`` until ``end_s`` (a sensor or its message stuck)."""
    out = np.array(values, dtype=float)
    span = (t >= start_s) & (t < end_s)
    out[span] = out[np.flatnonzero(span)[0]]
    return out


@pytest.mark.parametrize("channel", ["tractor_yaw_rate", "tractor_lat_accel", "steer", "trailer_yaw_rate",
                                     "trailer_lat_accel"])
def test_a_channel_frozen_in_the_manoeuvre_is_named_with_its_span(channel):
    # before: no finding (the correlations stayed above 0.5; laekf/laukf ran 5 deg off on the plant)
    ch = lane_change()
    ch[channel] = frozen(ch[channel], ch["time_s"], 2.0, 4.0)
    found = [f for f in findings(ch) if f.check == "frozen"]
    assert [f.channel for f in found] == [channel], [f.text() for f in findings(ch)]
    assert f"{channel} is frozen at" in found[0].message and "2.00-3.99 s" in found[0].message


def test_a_wheel_speed_frozen_while_the_speed_changes_is_named_a_locked_wheel_is_not():
    ch = braking(brake_from_s=1.0)
    ch["wheel_speed_1fr"] = frozen(ch["wheel_speed_1fr"], ch["time_s"], 2.0, 4.0)
    found = [f for f in findings(ch) if f.check == "frozen"]
    assert [f.channel for f in found] == ["wheel_speed_1fr"], [f.text() for f in found]
    locked = braking(brake_from_s=1.0)
    locked["wheel_speed_1fr"] = np.where(locked["time_s"] >= 2.0, 0.0, locked["wheel_speed_1fr"])
    assert [f for f in findings(locked) if f.check == "frozen"] == []


@pytest.mark.parametrize("channel", ["tractor_yaw_rate", "tractor_lat_accel", "steer"])
def test_an_unplugged_sensor_constant_throughout_is_named(channel):
    # before: no finding (the fits had no correlation and said "ok")
    ch = lane_change()
    ch[channel] = np.zeros_like(ch[channel])
    found = [f for f in findings(ch) if f.check == "frozen"]
    assert [f.channel for f in found] == [channel], [f.text() for f in findings(ch)]
    assert f"{channel} is constant (0" in found[0].message and "throughout" in found[0].message


def test_a_steer_held_still_while_the_yaw_rate_falls_is_not_frozen():
    # a steering robot holds the wheel (a quantised steer repeats exactly) while the vehicle brakes or
    # slides: the yaw rate changes without the steer; only a yaw rate turning both ways needs a steer
    ch = plough()
    ch["steer"] = np.where(ch["time_s"] >= 3.0, 0.4, ch["steer"])
    assert [f for f in findings(ch) if f.check == "frozen"] == []
    straight = lane_change()
    quiet = straight["time_s"] < 1.5                  # straight ahead: every channel may repeat its value
    for name in ("tractor_yaw_rate", "steer", "tractor_lat_accel"):
        straight[name] = np.where(quiet, 0.0, straight[name])
    assert [f for f in findings(straight) if f.check == "frozen"] == []


def test_a_fit_on_a_constant_channel_is_not_applicable_not_ok():
    # before: yaw_vs_steer "ok" with no correlation when the yaw rate read 0 throughout
    ch = lane_change()
    ch["tractor_yaw_rate"] = np.zeros_like(ch["tractor_yaw_rate"])
    status = {r.name: r.status for r in P.pre_estimation_checks(data(ch))}
    assert status["yaw_vs_steer"] == "not applicable" and status["frozen"] == "finding"


def _with_wheel_yaw(ch: dict[str, np.ndarray], half_track_m: float = 1.0) -> dict[str, np.ndarray]:
    """Unit 1's wheels from the true speed and yaw rate: the right side runs faster in a left turn."""
    ch = dict(ch)
    t = ch["time_s"]
    r = 0.12 * np.sin(2 * np.pi * 0.35 * t) * np.exp(-((t - 3.0) / 2.0) ** 2)
    rng = np.random.default_rng(9)
    for tag in ("1f", "1r"):
        for side, sign in (("l", -1.0), ("r", 1.0)):
            ch[f"wheel_speed_{tag}{side}"] = (U_M_S + sign * half_track_m * r) / RADIUS_M + rng.normal(0, 0.03, t.size)
    return ch


def _delayed(values: np.ndarray, seconds: float) -> np.ndarray:
    k = int(round(seconds * RATE_HZ))
    return np.concatenate([np.full(k, values[0]), values[:-k]])


def test_an_ins_on_a_clock_behind_the_can_is_named_with_the_offset():
    # before: no finding for an INS (yaw rate, a_y) 0.3 s behind the CAN's steer and wheel speeds
    ch = _with_wheel_yaw(lane_change())
    clean = {r.name: r for r in P.pre_estimation_checks(data(ch))}["clock_offset"]
    assert clean.status == "ok" and abs(clean.numbers["lag_s"]) < 0.03
    for name in ("tractor_yaw_rate", "tractor_lat_accel", "tractor_roll_rate"):
        ch[name] = _delayed(ch[name], 0.3)
    found = [f for f in findings(ch) if f.check == "clock_offset"]
    assert [f.channel for f in found] == ["tractor_yaw_rate"], [f.text() for f in findings(ch)]
    assert "lags the wheel speeds by 0.30 s" in found[0].message and "synchronise the loggers" in found[0].fix


def test_a_reference_on_a_clock_behind_the_observers_is_named_with_the_lag():
    ref, estimates, valid = _sideslips()
    assert P.reference_sign_check(ref, estimates, valid, RATE_HZ, "lateral_speed").findings == []
    result = P.reference_sign_check(_delayed(ref, 0.3), estimates, valid, RATE_HZ, "lateral_speed")
    assert [f.channel for f in result.findings] == ["lateral_speed"], [f.text() for f in result.findings]
    assert "lateral_speed lags every observer's estimate by" in result.findings[0].message
    assert result.numbers["lag_s"]["kf"] == pytest.approx(0.3, abs=0.02)


@pytest.mark.parametrize("unit", ["tractor", "trailer"])
def test_an_imu_in_sae_axes_names_its_yaw_rate_and_accelerometer_not_the_roll_or_steer(unit):
    # SAE axes (x forward, y right, z down) invert a unit's yaw rate and lateral acceleration, not its
    # roll rate. Before: the tractor's was named "steer looks inverted", the trailer's
    # "trailer_yaw_rate looks inverted" and "trailer_roll_rate looks inverted" (the roll rate is right)
    ch = lane_change()
    for kind in ("yaw_rate", "lat_accel"):
        ch[f"{unit}_{kind}"] = -ch[f"{unit}_{kind}"]
    found = findings(ch)
    assert sorted(f.channel for f in found) == [f"{unit}_lat_accel", f"{unit}_yaw_rate"], [f.text() for f in found]
    assert any("SAE axes" in f.message for f in found)


def test_every_lateral_channel_inverted_together_is_a_mirror_image_and_gives_no_finding():
    ch = lane_change()
    for name in ("steer", "tractor_yaw_rate", "tractor_lat_accel", "tractor_roll_rate", "trailer_yaw_rate",
                 "trailer_lat_accel", "trailer_roll_rate"):
        ch[name] = -ch[name]
    assert findings(ch) == []


def test_a_steer_stuck_straight_ahead_through_a_turn_in_is_named():
    # before: only a yaw rate turning both ways named a frozen steer; a J-turn's turn-in went unnamed
    ch = plough()
    ch["steer"] = frozen(ch["steer"], ch["time_s"], 0.5, 2.5)
    found = [f for f in findings(ch) if f.check == "frozen"]
    assert [f.channel for f in found] == ["steer"], [f.text() for f in findings(ch)]


def test_a_yaw_rate_frozen_in_a_gentle_low_mu_manoeuvre_is_named():
    # a_y within +-0.4 m/s^2 (gentler than a 40 km/h lane change at mu 0.12): a_y - u r moves by
    # 0.7 m/s^2 while the yaw rate is frozen, below the 1 m/s^2 of the first version
    ch = lane_change()
    for name in ("tractor_yaw_rate", "tractor_lat_accel", "steer", "trailer_yaw_rate", "trailer_lat_accel"):
        ch[name] = 0.15 * ch[name]
    ch["tractor_yaw_rate"] = frozen(ch["tractor_yaw_rate"], ch["time_s"], 2.0, 4.0)
    found = [f for f in findings(ch) if f.check == "frozen"]
    assert [f.channel for f in found] == ["tractor_yaw_rate"], [f.text() for f in findings(ch)]
