"""wheels.csv parsing, tick unwrapping and commanded displacement (pipeline.wheels)."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from pipeline.errors import PipelineError
from pipeline.wheels import (WHEELS, commanded_from_angles, parse_wheel_csv, rate_of,
                             read_wheel_log, unwrap_ticks)

R = 0.064


def _csv(frame: pd.DataFrame) -> str:
    return frame.to_csv(index=False, float_format="%.17g")


def _angles_frame(n=50, seed=0):
    rng = np.random.default_rng(seed)
    t = 3.0 + np.cumsum(rng.uniform(0.04, 0.06, n))
    base = 5.0 * (t - t[0])
    data = {"t_s": t}
    for k, w in enumerate(WHEELS):
        data[f"{w}_rad"] = 0.3 * k + base * (1.0 + 0.01 * k)
    return pd.DataFrame(data)


# ---------------------------------------------------------------- tick unwrapping (properties)

@st.composite
def counter_runs(draw):
    bits = draw(st.integers(min_value=4, max_value=64))
    modulus = 1 << bits
    start = draw(st.integers(min_value=0, max_value=modulus - 1))
    n = draw(st.integers(min_value=1, max_value=200))
    limit = min(modulus // 2 - 1, 2**55)  # below half a counter per sample (and int64 totals)
    steps = draw(st.lists(st.integers(min_value=-limit, max_value=limit), min_size=n - 1,
                          max_size=n - 1))
    signed = draw(st.booleans())
    return bits, start, steps, signed


@given(counter_runs())
@settings(max_examples=300, deadline=None)
def test_unwrap_recovers_cumulative_count(run):
    bits, start, steps, signed = run
    modulus = 1 << bits
    truth = np.concatenate([[0], np.cumsum(np.asarray(steps, dtype=object))]) if steps else [0]
    raw = [(start + int(c)) % modulus for c in truth]
    if signed:  # the same counter written as a signed integer of `bits` bits
        raw = [r - modulus if r >= modulus // 2 else r for r in raw]
    got = unwrap_ticks(raw, bits)
    assert [int(v) for v in got] == [int(v) for v in truth]


@given(st.integers(min_value=0, max_value=2**16 - 1), st.integers(min_value=1, max_value=2000),
       st.integers(min_value=2, max_value=400))
@settings(max_examples=200, deadline=None)
def test_unwrap_through_csv_constant_speed(start, ticks_per_sample, n):
    bits = 16
    truth = np.arange(n, dtype=np.int64) * ticks_per_sample
    raw = (start + truth) % (1 << bits)
    frame = pd.DataFrame({"t_s": 0.05 * np.arange(n)})
    for w in WHEELS:
        frame[f"{w}_ticks"] = raw
    meta = {"encoder": {"ticks_per_rev": 4096, "counter_bits": bits}}
    log = parse_wheel_csv(frame.to_csv(index=False), meta)
    np.testing.assert_allclose(log["FL_rad"], truth * 2 * math.pi / 4096, rtol=0, atol=1e-12)


def test_unwrap_without_counter_bits_is_cumulative():
    assert list(unwrap_ticks([10, 5, -20, 100], None)) == [0, -5, -30, 90]


def test_ticks_without_ticks_per_rev_is_refused():
    frame = pd.DataFrame({"t_s": [0.0, 0.1]} | {f"{w}_ticks": [1, 2] for w in WHEELS})
    with pytest.raises(PipelineError, match="ticks_per_rev") as err:
        parse_wheel_csv(frame.to_csv(index=False), {}, path="x/wheels.csv", drive="d1")
    assert "FL_ticks" in str(err.value) and "d1" in str(err.value) and "wheels.csv" in str(err.value)


# ---------------------------------------------------------------- CSV errors name the problem

def test_missing_column_named():
    frame = _angles_frame().drop(columns=["RL_rad"])
    with pytest.raises(PipelineError, match="RL_rad") as err:
        parse_wheel_csv(_csv(frame), path="raw/d/wheels.csv", drive="d")
    assert "drive 'd'" in str(err.value) and "raw/d/wheels.csv" in str(err.value)


def test_missing_t_s_named():
    frame = _angles_frame().drop(columns=["t_s"])
    with pytest.raises(PipelineError, match="'t_s'"):
        parse_wheel_csv(_csv(frame))


def test_time_not_increasing_names_row():
    frame = _angles_frame()
    frame.loc[7, "t_s"] = frame.loc[6, "t_s"]
    with pytest.raises(PipelineError, match=r"strictly increasing; data row 8 \(line 9"):
        parse_wheel_csv(_csv(frame))


def test_nan_names_column_and_row():
    frame = _angles_frame()
    text = _csv(frame).splitlines()
    cells = text[5].split(",")
    cells[3] = "nan"
    text[5] = ",".join(cells)
    with pytest.raises(PipelineError, match=r"data row 5 \(line 6 ") as err:
        parse_wheel_csv("\n".join(text))
    assert frame.columns[3] in str(err.value)


def test_empty_value_names_column_and_row():
    frame = _angles_frame()
    text = _csv(frame).splitlines()
    cells = text[2].split(",")
    cells[1] = ""
    text[2] = ",".join(cells)
    with pytest.raises(PipelineError, match=r"data row 2 \(line 3 .*got empty") as err:
        parse_wheel_csv("\n".join(text))
    assert "FL_rad" in str(err.value)


@pytest.mark.parametrize("text", ["", "   \n", "t_s,FL_rad,FR_rad,RL_rad,RR_rad\n"])
def test_empty_file(text):
    with pytest.raises(PipelineError, match="empty|no samples"):
        parse_wheel_csv(text)


def test_partial_optional_group_refused():
    frame = _angles_frame()
    frame["FL_vel_rads"] = 1.0
    with pytest.raises(PipelineError, match="FR_vel_rads"):
        parse_wheel_csv(_csv(frame))


def test_optional_columns_kept():
    frame = _angles_frame()
    for w in WHEELS:
        frame[f"{w}_vel_rads"] = 5.0
        frame[f"{w}_torque_Nm"] = 0.1
        frame[f"{w}_cmd_rads"] = 5.2
    log = parse_wheel_csv(_csv(frame))
    com = commanded_from_angles(log, R)
    assert list(com.columns[:7]) == ["t_s", "FL_m", "FR_m", "RL_m", "RR_m", "s_cmd_m", "v_cmd_mps"]
    for w in WHEELS:
        for suf in ("vel_rads", "torque_Nm", "cmd_rads"):
            assert f"{w}_{suf}" in com.columns
    np.testing.assert_allclose(com["v_wheels_mps"], 5.0 * R)


def test_missing_file():
    with pytest.raises(PipelineError, match="does not exist"):
        read_wheel_log("/nonexistent/wheels.csv", {})


def test_non_utf8_file(tmp_path):
    p = tmp_path / "wheels.csv"
    p.write_bytes(b"t_s,FL_rad\n\xff\xfe\x00\x01")
    with pytest.raises(PipelineError, match="UTF-8"):
        read_wheel_log(p, {})


# ---------------------------------------------------------------- fuzzing: only PipelineError

_tokens = st.sampled_from(["t_s", "FL_rad", "FR_rad", "RL_rad", "RR_rad", "FL_ticks", "FR_ticks",
                           "RL_ticks", "RR_ticks", "FL_vel_rads", "1", "-2.5", "nan", "inf", "",
                           "1e400", "abc", '"', "0x10", " 3 ", "\t", "1,2", "2**64"])


@given(st.lists(st.lists(_tokens, min_size=0, max_size=8), min_size=0, max_size=8),
       st.booleans())
@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_fuzz_structured_csv_only_pipeline_error(rows, with_encoder):
    text = "\n".join(",".join(r) for r in rows)
    meta = {"encoder": {"ticks_per_rev": 1024, "counter_bits": 12}} if with_encoder else {}
    try:
        out = parse_wheel_csv(text, meta)
    except PipelineError:
        return
    assert np.all(np.diff(out["t_s"]) > 0)
    assert np.isfinite(out.to_numpy()).all()


@given(st.text(max_size=300))
@example("\ufeff")          # a byte-order mark alone (hypothesis found it: IndexError before)
@settings(max_examples=300, deadline=None)
def test_fuzz_arbitrary_text_only_pipeline_error(text):
    try:
        parse_wheel_csv(text, {"encoder": {"ticks_per_rev": 100}})
    except PipelineError:
        pass


@given(st.binary(max_size=200))
@settings(max_examples=100, deadline=None)
def test_fuzz_arbitrary_bytes_file(tmp_path_factory, data):
    p = tmp_path_factory.mktemp("fz") / "wheels.csv"
    p.write_bytes(b"t_s,FL_rad,FR_rad,RL_rad,RR_rad\n" + data)
    try:
        read_wheel_log(p, {})
    except PipelineError:
        pass


# ---------------------------------------------------------------- commanded displacement

def test_commanded_displacement_and_speed():
    rng = np.random.default_rng(3)
    t = 10.0 + np.cumsum(rng.uniform(0.03, 0.07, 300))
    tau = t - t[0]
    angle = 2.0 + 3.0 * tau + 0.4 * tau**2  # rad; omega = 3 + 0.8 tau
    log = pd.DataFrame({"t_s": t} | {f"{w}_rad": angle * (1 + 0.02 * k)
                                     for k, w in enumerate(WHEELS)})
    com = commanded_from_angles(log, R)
    assert com["FL_m"].iloc[0] == 0.0 and com["s_cmd_m"].iloc[0] == 0.0
    np.testing.assert_allclose(com["FR_m"], R * 1.02 * (angle - angle[0]), rtol=1e-12)
    mean_gain = np.mean([1 + 0.02 * k for k in range(4)])
    np.testing.assert_allclose(com["s_cmd_m"], R * mean_gain * (angle - angle[0]), rtol=1e-12)
    # quadratic in time: the local parabola gives the exact derivative, ends included
    np.testing.assert_allclose(com["v_cmd_mps"], R * mean_gain * (3.0 + 0.8 * tau), rtol=1e-9)


def test_rate_of_is_three_point_central_difference_at_20hz():
    t = np.array([0.0, 0.05, 0.11, 0.15, 0.2])
    y = np.sin(t * 7)
    d = rate_of(t, y, window_s=0.1)
    h1, h2 = t[2] - t[1], t[3] - t[2]
    expected = (-h2 / (h1 * (h1 + h2)) * y[1] + (h2 - h1) / (h1 * h2) * y[2]
                + h1 / (h2 * (h1 + h2)) * y[3])
    assert d[2] == pytest.approx(expected, rel=1e-9)


def test_per_wheel_radius():
    log = _angles_frame()
    radii = {"FL": 0.06, "FR": 0.064, "RL": 0.065, "RR": 0.07}
    com = commanded_from_angles(log, radii)
    for w in WHEELS:
        a = log[f"{w}_rad"].to_numpy()
        np.testing.assert_allclose(com[f"{w}_m"], radii[w] * (a - a[0]))


# ----------------------------------------------------------------------------- rate_of at scale

def _rate_of_per_window(t, y, window_s):
    """The definition: one least-squares parabola per sample (the former implementation)."""
    from pipeline.wheels import _window_bounds

    lo, hi = _window_bounds(t, window_s)
    out = np.empty(t.size)
    for i in range(t.size):
        tau, yy = t[lo[i]:hi[i]] - t[i], y[lo[i]:hi[i]] - y[i]
        out[i] = np.linalg.lstsq(np.vander(tau, 3, increasing=True), yy, rcond=None)[0][1]
    return out


@settings(max_examples=40, deadline=None)
@given(n=st.integers(3, 400), dt=st.floats(1e-4, 1.0), t0=st.floats(0, 1e5),
       window=st.floats(1e-3, 2.0), gap=st.floats(0, 10), seed=st.integers(0, 1000))
def test_rate_of_equals_the_per_window_least_squares(n, dt, t0, window, gap, seed):
    rng = np.random.default_rng(seed)
    t = t0 + np.cumsum(rng.uniform(0.3, 1.7, n) * dt)
    t[n // 2:] += gap
    y = 40.0 + 0.4 * (t - t0) + 0.05 * np.sin(3 * t) + rng.normal(0, 1e-3, n)
    fast, slow = rate_of(t, y, window_s=window), _rate_of_per_window(t, y, window)
    # both are float64 solutions of the same least squares; the noise of 1e-3 over windows of a
    # few samples makes slopes up to ~1e3 m/s, so compare relative to the largest slope
    scale = max(1.0, float(np.max(np.abs(slow))))
    assert np.max(np.abs(fast - slow)) < 1e-6 * scale


def test_rate_of_is_exact_on_a_parabola_an_hour_into_the_log():
    t = 3600.0 + np.arange(0, 60, 0.01)
    y = 1000.0 + 0.3 * (t - 3600) + 0.02 * (t - 3600) ** 2
    assert np.max(np.abs(rate_of(t, y) - (0.3 + 0.04 * (t - 3600)))) < 1e-8


def test_rate_of_is_linear_in_the_number_of_samples():
    """10^6 rows in 2 s (500 kHz) took ~20 min with one least-squares solve per sample. Now it is
    prefix sums. Timed in CPU seconds of this process, not wall seconds, so that other work on the
    machine does not count (wall time failed this test once at load 12): measured 0.07-0.09 CPU s
    for 10^5 rows and 0.75-1.04 CPU s for 10^6 at load 11 on this project's 2-core machine (wall
    3.8-4.8 s). Bounds: 10x the rows may cost at most 20x the time (linear gives 10x, 10-14x with
    the larger arrays' cache misses; the old per-sample solve with 10x denser windows 100x), and
    10^6 rows under 2 CPU s (twice the slowest measured)."""
    import time

    rng = np.random.default_rng(0)

    def cpu_s(n):
        t = np.unique(rng.uniform(0.0, 2.0, n))
        y = np.cumsum(rng.normal(0, 1, t.size)) * 1e-3
        t0 = time.process_time()
        rate_of(t, y)
        return time.process_time() - t0

    small = min(cpu_s(100_000) for _ in range(3))
    large = min(cpu_s(1_000_000) for _ in range(2))
    assert large < 2.0, f"10^6 rows took {large:.2f} CPU s"
    assert large < 20 * max(small, 0.02), f"10^5: {small:.3f} CPU s, 10^6: {large:.3f} CPU s"


# ----------------------------------------------------------------------------- units and separators

def _log_text(t_s, sep=",", decimal="."):
    rows = [sep.join(["t_s", "FL_rad", "FR_rad", "RL_rad", "RR_rad"])]
    for i, t in enumerate(t_s):
        values = [f"{t:.6f}"] + [f"{0.5 * i:.3f}"] * 4
        rows.append(sep.join(v.replace(".", decimal) for v in values))
    return "\n".join(rows) + "\n"


@pytest.mark.parametrize("unit, factor", [("milliseconds", 1e3), ("microseconds", 1e6),
                                          ("nanoseconds", 1e9)])
@pytest.mark.parametrize("rate_hz", [20.0, 100.0, 1000.0])
def test_t_s_in_another_unit_names_the_factor(unit, factor, rate_hz):
    t = (1000.0 + np.arange(50) / rate_hz) * factor
    with pytest.raises(PipelineError) as err:
        parse_wheel_csv(_log_text(t), path="raw/d/wheels.csv", drive="d")
    msg = str(err.value)
    assert f"t_s looks like {unit}" in msg and f"divide the column by {factor:g}" in msg, msg
    assert err.value.key == "t_s" and "sync.offset_s" not in msg


@pytest.mark.parametrize("rate_hz", [2.5, 20.0, 1000.0])
def test_t_s_in_seconds_is_accepted_at_any_usual_rate(rate_hz):
    frame = parse_wheel_csv(_log_text(1.7e9 + np.arange(50) / rate_hz))
    assert len(frame) == 50


@pytest.mark.parametrize("sep, decimal, expected", [
    (";", ",", "separated by semicolons ('t_s;FL_rad;FR_rad;RL_rad;RR_rad') and the numbers use decimal commas"),
    (";", ".", "separated by semicolons"),
    ("\t", ".", "separated by tabs"),
])
def test_other_separators_and_decimal_commas_get_the_export_fix(sep, decimal, expected):
    with pytest.raises(PipelineError) as err:
        parse_wheel_csv(_log_text(np.arange(20) * 0.01, sep=sep, decimal=decimal), path="wheels.csv")
    msg = str(err.value)
    assert expected in msg and "',' as the field separator and '.' as the decimal mark" in msg, msg
    assert "sync.offset_s" not in msg


def test_decimal_commas_in_a_comma_separated_file_are_named():
    with pytest.raises(PipelineError, match="decimal commas"):
        parse_wheel_csv(_log_text(np.arange(20) * 0.01, decimal=","), path="wheels.csv")
