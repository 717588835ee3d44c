"""The one parameter checker (link/validate.py): its messages, in order, and the field it names."""

import math
import pickle
from dataclasses import dataclass

import numpy as np
import pytest

from link.validate import Check, ParamError, is_number


@dataclass
class Params:
    rate_hz: object = 1.0
    gain: object = 0.0
    cutoff_m: object = None
    count: object = 3
    mode: object = "a"
    vec: object = (1.0, 2.0)


def refusal(check, **changes) -> ParamError:
    with pytest.raises(ParamError) as info:
        check(Params(**changes))
    return info.value


def test_a_param_error_is_a_value_error_naming_its_fields():
    err = ParamError("fec_k must be < fec_n", "fec_k", "fec_n")
    assert isinstance(err, ValueError) and (err.field, err.fields) == ("fec_k", ("fec_k", "fec_n"))
    assert ParamError("no one field").field is None and ParamError("x", None).fields == ()
    again = pickle.loads(pickle.dumps(err))
    assert (type(again), str(again), again.fields) == (ParamError, str(err), err.fields)


def test_number_says_the_first_rule_broken_with_what_the_field_is():
    def check(p):
        Check(p, "P.").number("rate_hz", gt=0, le=100, why="the rate", because="never zero")

    for value, message in [
        ("1", "P.rate_hz must be a number (the rate); got '1'"),
        (True, "P.rate_hz must be a number (the rate); got True"),
        (math.inf, "P.rate_hz must be finite (the rate); got inf"),
        (math.nan, "P.rate_hz must be finite (the rate); got nan"),
        (0, "P.rate_hz must be > 0 and <= 100 (the rate; never zero); got 0"),
        (101.0, "P.rate_hz must be > 0 and <= 100 (the rate; never zero); got 101.0"),
    ]:
        err = refusal(check, rate_hz=value)
        assert (str(err), err.field) == (message, "rate_hz")
    assert Check(Params(rate_hz=np.float32(2)), "P.").number("rate_hz", gt=0) == 2.0  # numpy is a number


def test_optional_and_ranges_and_inf_when_allowed():
    check = Check(Params())
    assert check.number("cutoff_m", gt=0, optional=True) is None
    err = refusal(lambda p: Check(p).number("cutoff_m", gt=0, optional=True, why="radius"), cutoff_m=0.0)
    assert str(err) == "cutoff_m must be > 0 (radius) or unset; got 0.0"
    err = refusal(lambda p: Check(p).number("gain", ge=0, le=1), gain=2)
    assert str(err) == "gain must be within 0..1; got 2"
    assert Check(Params(gain=math.inf)).number("gain", ge=0, finite=False) == math.inf
    with pytest.raises(ParamError, match="must be finite"):
        Check(Params(gain=math.nan)).number("gain", finite=False)


def test_positive_and_non_negative_say_the_whole_rule_for_every_failure():
    for value in (0.0, -1, math.inf, "x", None):
        err = refusal(lambda p: Check(p, "P.").positive("gain", "rate_hz"), gain=value)
        assert (str(err), err.field) == (f"P.gain must be a finite number > 0; got {value!r}", "gain")
    err = refusal(lambda p: Check(p).non_negative("gain", finite=False), gain=-0.5)
    assert str(err) == "gain must be a number >= 0; got -0.5"
    Check(Params(gain=math.inf)).non_negative("gain", finite=False)


def test_integer_one_of_vector_rule_and_nested_paths():
    for value in (2.0, True, -1):
        err = refusal(lambda p: Check(p).integer("count", ge=0, why="how many"), count=value)
        assert str(err) == f"count must be an integer >= 0 (how many); got {value!r}"
    err = refusal(lambda p: Check(p, "P.").one_of("mode", ("a", "b")), mode="c")
    assert str(err) == "P.mode must be one of ('a', 'b'); got 'c'"
    assert Check(Params(vec=[1, 2])).vector("vec", 2, "x, y") == (1.0, 2.0)
    err = refusal(lambda p: Check(p).vector("vec", 2, "x, y"), vec=(1.0,))
    assert str(err) == "vec must have length 2 (x, y); got 1 values [1.0]"
    err = refusal(lambda p: Check(p, "Imu.", "gyro.").rule(False, "gain must be < count", "gain", "count"))
    assert (str(err), err.fields) == ("Imu.gyro.gain must be < count", ("gyro.gain", "gyro.count"))

    class Own(ParamError):
        pass

    with pytest.raises(Own):
        Check(Params(gain=-1), error=Own).positive("gain")


def test_is_number():
    assert is_number(1) and is_number(np.int64(1)) and is_number(2.5)
    assert not is_number(True) and not is_number("1") and not is_number(None)
