"""The shared rate meter: rates of regular, stalled and reset event streams."""

import pytest

from ntuhr_bringup.rate import RateCheck, RateMeter


def ticks(meter, hz, t0, t1):
    n = int(round((t1 - t0) * hz))
    for k in range(n):
        meter.tick(t0 + k / hz)
    return t0 + (n - 1) / hz


def test_rate_of_a_regular_stream_before_and_after_the_window_fills():
    m = RateMeter(window_s=5.0)
    assert m.rate_hz() is None
    m.tick(0.0)
    assert m.rate_hz(0.0) is None
    last = ticks(m, 10.0, 0.1, 2.0)
    assert m.rate_hz(last) == pytest.approx(10.0, rel=1e-6)
    last = ticks(m, 10.0, 2.0, 20.0)
    assert m.rate_hz(last) == pytest.approx(10.0, rel=0.03)


def test_a_stall_lowers_the_rate_as_it_lasts_and_time_going_back_restarts():
    m = RateMeter(window_s=5.0)
    last = ticks(m, 10.0, 0.0, 10.0)
    assert m.rate_hz(last + 2.5) == pytest.approx(5.0, rel=0.05)
    assert m.rate_hz(last + 6.0) == 0.0
    m.tick(1.0)  # a reset of the simulation: time runs back
    assert m.rate_hz() is None
    assert m.total == 101


def test_check_against_the_input_rate_says_when_the_node_falls_behind():
    c = RateCheck("depth")
    for k in range(100):  # pairs at 10 Hz, every third one matched
        t = k / 10
        c.arrived(t)
        if k % 3 == 0:
            c.done(t)
    r = c.report(9.9)
    assert not r.ok
    assert r.expected_hz == pytest.approx(10.0, rel=0.03)
    assert r.rate_hz == pytest.approx(10 / 3, rel=0.1)
    assert "depth at 3.4 Hz of 10.0 Hz: cannot keep the rate" == r.text
    assert set(r.values) == {"depth_rate_hz", "depth_expected_hz"}


def test_check_against_a_fixed_target_and_a_node_that_serves_nothing():
    c = RateCheck("camera", target_hz=10.0)
    assert c.report(0.0).ok  # nothing measured yet: no complaint
    for k in range(60):
        c.done(k / 10)
    assert c.report(5.9).ok
    idle = RateCheck("faces")
    for k in range(60):
        idle.arrived(k / 10)
    r = idle.report(5.9)
    assert not r.ok and r.rate_hz == 0.0


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"target_hz": 0.0}, "target rate"),
    ({"min_fraction": 0.0}, "min_fraction"),
    ({"window_s": -1.0}, "rate window"),
])
def test_bad_settings_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RateCheck("x", **kwargs)
