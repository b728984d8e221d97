"""core.validate on hostile values: whole parsed files (check_tree), integers too large for a float, values whose
repr would be long or recurse, and the limits on sizes."""

import json
import math

import pytest

from freespace.core import validate
from freespace.core.errors import FreespaceInputError


def _refusal(data, **kwargs) -> str:
    with pytest.raises(FreespaceInputError) as info:
        validate.check_tree(data, **kwargs)
    return str(info.value)


def test_check_tree_names_where_the_bad_number_is():
    doc = json.loads('{"config": {"grid": {"resolution": 0.01}, "mean": [0.5, NaN]}}')
    assert _refusal(doc) == "config.mean[1] must be a finite number, got NaN"
    assert _refusal({"a": [{"b": math.inf}]}) == "a[0].b must be a finite number, got Infinity"
    assert _refusal({"a": -math.inf}) == "a must be a finite number, got -Infinity"
    assert _refusal({"a b": {"\n": 10**400}}) == (
        "['a b']['\\n'] must be a number within 64 bits (|n| <= 2**63 - 1, MAX_FILE_INT), got an integer of 400+ digits"
    )
    assert _refusal([2**63]).startswith("[0] must be a number within 64 bits")


def test_check_tree_passes_what_settings_hold():
    validate.check_tree({"a": [1, 2.5, "x", None, True, {"b": []}], "n": 2**63 - 1, "m": -(2**63 - 1)})
    validate.check_tree({"metadata": {"loss": math.nan, "h": [math.inf]}, "x": 1}, allow_nonfinite=("metadata",))
    assert "x must be a finite number" in _refusal({"metadata": {}, "x": math.nan}, allow_nonfinite=("metadata",))
    # only the top-level key is lenient, not one of the same name further down
    assert _refusal({"config": {"metadata": math.nan}}, allow_nonfinite=("metadata",)).startswith("config.metadata")


def test_check_tree_bounds_the_nesting_without_recursion():
    deep: list = []
    node = deep
    for _ in range(100_000):  # far deeper than Python's recursion limit
        node.append([])
        node = node[0]
    assert "nested more than 32 deep (MAX_NESTING)" in _refusal(deep)
    assert "(depth 32)" in _refusal(deep)
    validate.check_tree(json.loads("[" * 32 + "]" * 32))  # the top level is depth 1
    assert "nested more than 32 deep" in _refusal(json.loads("[" * 33 + "]" * 33))
    validate.check_tree({"a": {"b": {"c": {"d": 1}}}}, max_depth=4)
    assert "a.b.c.d: nested more than 4 deep" in _refusal({"a": {"b": {"c": {"d": {}}}}}, max_depth=4)


def test_huge_integers_are_refused_by_every_check():
    huge = 10**400
    for check in (
        lambda: validate.number("C", "x", huge),
        lambda: validate.finite("C", "x", huge),
        lambda: validate.probability("C", "p", huge),
        lambda: validate.dropout("C", "p", huge),
        lambda: validate.pair("C", "r", [0, huge], 0, 5),
        lambda: validate.numbers("C", "m", [1, huge], 2),
        lambda: validate.integer("C", "n", huge, 1, 10),
    ):
        with pytest.raises(
            FreespaceInputError, match=r"^C\.\w+(\[1\])? must be .*(an integer of 400\+ digits|0\.\.\.0)"
        ):
            check()
    assert not validate.is_finite_number(huge) and validate.is_finite_number(2**1000)
    assert not validate.is_finite_number(math.nan) and not validate.is_finite_number(True)


def test_show_keeps_messages_short():
    assert validate.show(10**5000) == "an integer of 5000+ digits"
    deep: list = []
    node = deep
    for _ in range(10_000):
        node.append([])
        node = node[0]
    assert len(validate.show(deep)) < 40
    assert len(validate.show("x" * 10_000)) < 80 and len(validate.show(list(range(10_000)))) < 60


def test_limits_are_named():
    with pytest.raises(FreespaceInputError, match=r"C\.hidden must be an integer in \[1, 8\] \(MAX_X\), got 9"):
        validate.integer("C", "hidden", 9, 1, 8, limit="MAX_X")
    with pytest.raises(FreespaceInputError, match=r"C\.s\[0\] must be an integer in \[1, 8192\] \(MAX_IMAGE_SIDE\)"):
        validate.size("C", "s", [100_000, 100_000])
    assert validate.size("C", "s", [8192, 1]) == (8192, 1)
    validate.batch_pixels("C", 4, (8192, 8192))
    with pytest.raises(FreespaceInputError, match=r"batch_size 5 x crop_size 8192 x 8192 = .* MAX_BATCH_PIXELS"):
        validate.batch_pixels("C", 5, (8192, 8192))
