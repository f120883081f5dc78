"""placebench.checks: constructor arguments are the type asked for, or a named error; never converted."""

from __future__ import annotations

import math

import numpy as np
import pytest

from placebench.checks import check_choice, check_int, check_ints, check_number, check_numbers
from placebench.errors import LocalizerArgumentError, MatcherInputError


def test_integers_are_taken_as_they_are():
    assert check_int(3, "k") == 3 and type(check_int(np.int32(3), "k")) is int
    assert check_ints(np.array([2, 3]), "size", count=2) == (2, 3)


@pytest.mark.parametrize("value", [2.5, 2.0, True, np.bool_(True), "3", None, np.float64(3.0), [3]])
def test_anything_else_is_not_an_integer(value):
    with pytest.raises(LocalizerArgumentError, match=r"^loc: k must be an integer >= 1, got "):
        check_int(value, "k", minimum=1, who="loc")


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, "0.5", True, None, 1e400])
def test_numbers_are_finite_reals(value):
    with pytest.raises(LocalizerArgumentError, match=r"^x must be a finite number > 0 and <= 2, got "):
        check_number(value, "x", above=0, maximum=2)


def test_bounds_and_the_error_class_are_the_callers():
    assert check_number(np.float32(0.5), "x", minimum=0, maximum=1) == 0.5 and check_number(1, "x") == 1.0
    with pytest.raises(MatcherInputError, match=r"^m: x must be a finite number >= 0 and <= 1, got float 1.5$"):
        check_number(1.5, "x", minimum=0, maximum=1, who="m", error=MatcherInputError)
    with pytest.raises(LocalizerArgumentError, match=r"^size must be 2 integers >= 1, got tuple \(1, 2, 3\)$"):
        check_ints((1, 2, 3), "size", count=2, minimum=1)
    assert check_numbers([1, 2.5], "v", above=0) == (1.0, 2.5)
    with pytest.raises(LocalizerArgumentError, match=r"^v\[1\] must be a finite number > 0, got float -1.0$"):
        check_numbers([1, -1.0], "v", above=0)
    assert check_choice("fc6", "layer", ("fc6", "conv3")) == "fc6"
    with pytest.raises(LocalizerArgumentError, match=r"^layer must be one of 'conv3', 'fc6', got str 'fc7'$"):
        check_choice("fc7", "layer", ("fc6", "conv3"))
