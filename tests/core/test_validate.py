"""core.validate: each check returns the canonical value and refuses booleans, NaN, infinities and bounds alike."""

import math

import pytest

from freespace.core import validate
from freespace.core.errors import FreespaceInputError


def test_values_come_back_in_their_canonical_types():
    assert validate.integer("C", "n", 3, 1) == 3
    assert validate.integer("C", "n", 5, 1, 5) == 5
    assert validate.number("C", "lr", 1, 0.0, lo_open=True) == 1.0 and isinstance(validate.number("C", "x", 1), float)
    assert validate.probability("C", "p", 1) == 1.0
    assert validate.boolean("C", "b", False) is False
    assert validate.size("C", "s", [360, 640]) == (360, 640)
    assert validate.pair("C", "r", [1, 2], 0, 5) == (1.0, 2.0)
    assert validate.pair("C", "r", (1, 2), 0, 5, integer=True) == (1, 2)
    assert validate.choice("C", "k", "poly", ("poly", "cosine")) == "poly"


@pytest.mark.parametrize(
    ("check", "fragment"),
    [
        (lambda: validate.integer("C", "n", True, 0), "C.n must be an integer >= 0, got True"),
        (lambda: validate.integer("C", "n", 2.0, 0), "must be an integer"),
        (lambda: validate.integer("C", "n", 9, 1, 8), "must be an integer in [1, 8], got 9"),
        (lambda: validate.number("C", "lr", math.nan, 0.0), "C.lr must be a number in [0.0, inf], got nan"),
        (lambda: validate.number("C", "lr", math.inf, 0.0), "got inf"),
        (lambda: validate.number("C", "lr", 0.0, 0.0, lo_open=True), "must be a number in (0.0, inf]"),
        (lambda: validate.number("C", "x", 0.5, 0.0, 0.5, hi_open=True), "[0.0, 0.5)"),
        (lambda: validate.number("C", "x", "1", 0.0), "got '1'"),
        (lambda: validate.probability("C", "p", 1.5), "C.p must be a probability in [0, 1]"),
        (lambda: validate.probability("C", "p", math.nan), "probability"),
        (lambda: validate.boolean("C", "b", 1), "C.b must be true or false, got 1"),
        (lambda: validate.size("C", "s", [360]), "must be [height, width] in pixels"),
        (lambda: validate.size("C", "s", [360, 0]), "C.s[1] must be an integer in [1, 8192] (MAX_IMAGE_SIDE)"),
        (lambda: validate.pair("C", "r", [2, 1], 0, 5), "must satisfy 0 <= low <= high <= 5"),
        (lambda: validate.pair("C", "r", [1, math.nan], 0, 5), "pair of finite numbers"),
        (lambda: validate.pair("C", "r", [1, 2.5], 0, 5, integer=True), "pair of integers"),
        (lambda: validate.choice("C", "k", "step", ("poly", "cosine")), "must be one of ('poly', 'cosine')"),
        (lambda: validate.number("", "x", -1.0, 0.0), "x must be a number"),
    ],
)
def test_bad_values_are_refused_with_one_wording(check, fragment):
    with pytest.raises(FreespaceInputError) as info:
        check()
    assert fragment in str(info.value)
