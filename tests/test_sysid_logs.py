"""The log loader: format, units, and clear errors for bad logs."""

import numpy as np
import pytest

from furuta_gym import FurutaParams
from furuta_gym.sysid import experiments, fit, synth
from furuta_gym.sysid.logs import Log, check_log, load_log

HEADER = "t,voltage,theta,alpha"


@pytest.fixture(scope="module")
def good_log():
    e = experiments.chirp(3.0, duration=2.0)
    return synth.synth_log(FurutaParams(), e.voltage, e.dt, e.x0, seed=1, name="chirp", experiment="chirp")


def write(tmp_path, rows, header=HEADER, name="log.csv"):
    path = tmp_path / name
    path.write_text(header + "\n" + "\n".join(rows) + "\n")
    return path


def rows_of(log):
    return [",".join(repr(float(x)) for x in row) for row in zip(log.t, log.voltage, log.theta, log.alpha)]


def test_round_trip_csv_keeps_values_and_metadata(tmp_path, good_log):
    back = load_log(good_log.to_csv(tmp_path / "x.csv"))
    for k in ("t", "voltage", "theta", "alpha"):
        np.testing.assert_array_equal(getattr(back, k), getattr(good_log, k))
    assert back.experiment == "chirp" and back.dt == pytest.approx(1e-3)


def test_extra_columns_any_order_and_counts(tmp_path, good_log):
    cpr = 4096
    counts = lambda a: np.round(a / (2 * np.pi / cpr)).astype(int)
    rows = [
        f"{c},{a},{float(t)!r},{float(v)!r},7"
        for t, v, a, c in zip(good_log.t, good_log.voltage, counts(good_log.theta), counts(good_log.alpha - np.pi))
    ]
    path = write(tmp_path, rows, header="alpha,theta,t,voltage,current")
    log = load_log(path, counts_per_rev=cpr, alpha_ref="hanging")
    np.testing.assert_allclose(log.theta, good_log.theta, atol=1e-12)
    np.testing.assert_allclose(log.alpha, good_log.alpha, atol=1e-9)


def test_unsorted_time_names_the_line(tmp_path, good_log):
    rows = rows_of(good_log)
    rows[10], rows[11] = rows[11], rows[10]
    with pytest.raises(ValueError, match=r"line 13: time is not increasing"):
        load_log(write(tmp_path, rows))


@pytest.mark.parametrize(
    "cell, message",
    [
        ("nan", "non-finite value 'nan' in column 'alpha'"),
        ("abc", "non-numeric value 'abc' in column 'alpha'"),
        ("", "missing value in column 'alpha'"),
    ],
)
def test_bad_values_name_line_and_column(tmp_path, good_log, cell, message):
    rows = rows_of(good_log)
    parts = rows[100].split(",")
    rows[100] = ",".join(parts[:3] + [cell])
    with pytest.raises(ValueError, match=f"line 102: {message}"):
        load_log(write(tmp_path, rows))


def test_missing_column_and_empty(tmp_path, good_log):
    with pytest.raises(ValueError, match=r"lacks column\(s\) \['voltage'\]"):
        load_log(write(tmp_path, ["0,0,0"], header="t,theta,alpha"))
    with pytest.raises(ValueError, match="no data rows"):
        load_log(write(tmp_path, []))
    with pytest.raises(ValueError, match="does not exist"):
        load_log(tmp_path / "nope.csv")


def test_too_short(tmp_path, good_log):
    with pytest.raises(ValueError, match="too short: 150 samples"):
        load_log(write(tmp_path, rows_of(good_log)[:150]))


def test_no_excitation(tmp_path):
    n = 2000
    rows = [f"{k * 1e-3!r},0.0,0.0,{np.pi!r}" for k in range(n)]
    with pytest.raises(ValueError, match="no excitation"):
        load_log(write(tmp_path, rows))


def test_dropped_samples(tmp_path, good_log):
    rows = rows_of(good_log)
    del rows[500:510]
    with pytest.raises(ValueError, match="line 502: gap of 0.011 s"):
        load_log(write(tmp_path, rows))


def test_check_log_on_arrays_and_outside_torque(good_log):
    bad = Log(good_log.t, good_log.voltage, good_log.theta.copy(), good_log.alpha)
    bad.theta[7] = np.nan
    with pytest.raises(ValueError, match="sample 7: non-finite .* column 'theta'"):
        check_log(bad)
    pushed = Log(good_log.t, np.zeros_like(good_log.voltage), good_log.theta, good_log.alpha, name="pushed")
    with pytest.raises(ValueError, match="outside torque"):
        fit.least_squares_fit([pushed], FurutaParams())
