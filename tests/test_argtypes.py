"""The scripts' argparse types: what they accept, what they refuse, and how argparse reports it."""
import argparse

import pytest
from hypothesis import given
from hypothesis import strategies as st

from vibsand.cli import argtypes

Bad = argparse.ArgumentTypeError


@given(st.lists(st.tuples(st.integers(1, 10**6), st.integers(8, 10**6)), min_size=1, max_size=6))
def test_sizes_round_trip_any_list_of_members_by_cells(pairs):
    text = ",".join(f"{m}x{n}" for m, n in pairs)
    assert argtypes.sizes()(text) == pairs
    assert argtypes.sizes()(text.upper()) == pairs


@pytest.mark.parametrize("text", ["64y256", "64x", "x256", "64x256x2", "0x256", "64x7", "", ",", "axb"])
def test_sizes_refuse_what_is_not_a_valid_members_by_cells(text):
    with pytest.raises(Bad):
        argtypes.sizes()(text)


def test_sizes_bounds_are_the_callers():
    assert argtypes.sizes(4, 16)("4x16") == [(4, 16)]
    with pytest.raises(Bad, match="members must be >= 4 and cells >= 16"):
        argtypes.sizes(4, 16)("2x256")
    assert argtypes.sizes(empty=True)("none") == [] and argtypes.sizes(empty=True)("") == []
    with pytest.raises(Bad, match="'none' is not MxN"):
        argtypes.sizes()("none")


def test_names_keep_order_and_refuse_unknown_names():
    parse = argtypes.names_of("float32", "float64")
    assert parse("float64,float32") == ["float64", "float32"]
    assert parse("") == []
    with pytest.raises(Bad, match="'float16' is not one of float32, float64"):
        parse("float32,float16")
    with pytest.raises(Bad, match="at least one"):
        argtypes.names_of("a", "b", empty=False)("")
    with pytest.raises(Bad, match="'float32' is named twice"):
        parse("float32,float64,float32")


@given(st.lists(st.integers(-50, 50), max_size=8))
def test_ints_in_accepts_exactly_the_lists_inside_the_range(values):
    parse = argtypes.ints_in(-10, 10)
    text = ",".join(map(str, values))
    if all(-10 <= v <= 10 for v in values):
        assert parse(text) == values
    else:
        with pytest.raises(Bad, match=r"allowed range is \[-10, 10\]"):
            parse(text)


def test_ints_in_refuses_non_integers_and_empty_where_asked():
    with pytest.raises(Bad, match="'1.5' is not an integer"):
        argtypes.ints_in(0, 10)("1,1.5")
    with pytest.raises(Bad):
        argtypes.ints_in(0, 10, empty=False)(" , ")
    assert argtypes.ints_in(1)("3,1000000") == [3, 1000000]      # no upper bound
    assert argtypes.ints_in(1, increasing=True)("5,50") == [5, 50]
    for text in ("50,5", "5,5"):
        with pytest.raises(Bad, match="not increasing"):
            argtypes.ints_in(1, increasing=True)(text)


def test_int_at_least_checks_the_bound_and_the_multiple():
    assert argtypes.int_at_least(1)("7") == 7
    with pytest.raises(Bad, match=r"0: allowed range is \[1, inf\]"):
        argtypes.int_at_least(1)("0")
    assert argtypes.int_at_least(1024, multiple_of=512)("1536") == 1536
    with pytest.raises(Bad, match="multiple of 512"):
        argtypes.int_at_least(1024, multiple_of=512)("1100")
    with pytest.raises(Bad, match="not an integer"):
        argtypes.int_at_least(1)("two")


@pytest.mark.parametrize("text", ["nan", "inf", "-inf", "abc"])
def test_numbers_refuse_non_finite_and_non_numbers(text):
    with pytest.raises(Bad):
        argtypes.number_in(0)(text)


def test_number_in_open_and_closed_bounds():
    assert argtypes.number_in(0)("0") == 0.0
    with pytest.raises(Bad, match=r"allowed range is \(0, inf\]"):
        argtypes.number_in(0, lo_open=True)("0")
    with pytest.raises(Bad, match=r"1.5: allowed range is \[0, 1\]"):
        argtypes.number_in(0, 1)("1.5")


def test_interval_needs_two_increasing_numbers_in_range():
    assert argtypes.interval(0)("1.8,3.6") == (1.8, 3.6)
    for text in ("3.6,1.8", "2,2", "1", "1,2,3", "-1,2", "1,x"):
        with pytest.raises(Bad):
            argtypes.interval(0)(text)


def test_scan_needs_start_stop_and_a_positive_step():
    assert argtypes.scan(0)("2.9,3.9,0.05") == (2.9, 3.9, 0.05)
    for text in ("3.9,2.9,0.05", "2.9,3.9,0", "2.9,3.9,-0.1", "2.9,3.9", "0,1,1e-9"):
        with pytest.raises(Bad):
            argtypes.scan(0)(text)


def test_device_spellings_follow_the_backend_rule():
    for ok, name in (("cpu", "cpu"), ("cuda", "cuda:0"), ("cuda:0", "cuda:0"), ("cuda:7", "cuda:7")):
        assert argtypes.device()(ok) == name
    for bad in ("gpu", "cuda:", "cuda:x", "CPU", ""):
        with pytest.raises(Bad, match='must be "cpu", "cuda" or "cuda:N"'):
            argtypes.device()(bad)


def test_argparse_turns_a_refusal_into_exit_2_naming_the_flag(capsys):
    ap = argparse.ArgumentParser(prog="t")
    ap.add_argument("--sizes", type=argtypes.sizes())
    with pytest.raises(SystemExit) as exc:
        ap.parse_args(["--sizes", "64y256"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "argument --sizes" in err and "64y256" in err and "Traceback" not in err
