"""Resource limits: their values from the environment, their refusals, and the documentation that lists them."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from freespace.core import limits
from freespace.core.errors import FreespaceInputError
from freespace.core.limits import LIMITS, MAX_INFLATE_RATIO, MAX_NPZ_BYTES, MAX_POINTS, Limit, check_inflation

DOC = Path(__file__).resolve().parents[2] / "docs" / "reliability.md"


def test_default_and_environment() -> None:
    limit = Limit("FREESPACE_TEST_LIMIT", 10, "points", "per cloud")
    assert limit.value({}) == 10
    assert limit.value({"FREESPACE_TEST_LIMIT": " "}) == 10
    assert limit.value({"FREESPACE_TEST_LIMIT": "250"}) == 250
    assert limit.value({"FREESPACE_TEST_LIMIT": "1_000_000"}) == 1_000_000


@pytest.mark.parametrize("raw", ["0", "-5", "1e6", "many", "2.5"])
def test_bad_environment_values_are_refused(raw: str) -> None:
    limit = Limit("FREESPACE_TEST_LIMIT", 10, "points", "per cloud")
    with pytest.raises(FreespaceInputError, match=r"FREESPACE_TEST_LIMIT=.* must be a positive integer"):
        limit.value({"FREESPACE_TEST_LIMIT": raw})


def test_check_names_file_amount_limit_and_variable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FREESPACE_MAX_POINTS", "1000")
    MAX_POINTS.check(1000, "scan.ply")  # at the limit: accepted
    with pytest.raises(FreespaceInputError) as info:
        MAX_POINTS.check(1001, "scan.ply", "PLY vertex element")
    assert str(info.value) == (
        "scan.ply: PLY vertex element of 1,001 points is over the limit of 1,000 points per cloud; "
        "raise it with FREESPACE_MAX_POINTS=<points> if the file is genuine"
    )


def test_the_environment_is_read_at_every_check(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FREESPACE_MAX_POINTS", "5")
    with pytest.raises(FreespaceInputError):
        MAX_POINTS.check(6, "a.ply")
    monkeypatch.setenv("FREESPACE_MAX_POINTS", "6")
    MAX_POINTS.check(6, "a.ply")


def test_inflation_grace_ratio_and_bytes(monkeypatch: pytest.MonkeyPatch) -> None:
    grace = limits.INFLATE_GRACE_BYTES
    check_inflation(grace, 1, "a.npz", "npz archive")  # anything up to the grace, whatever the ratio
    size = 100 << 20
    check_inflation(3 * size + grace, size, "a.npz", "npz archive")  # 3x its size plus the grace: accepted
    with pytest.raises(FreespaceInputError, match=r"a\.npz: .*\(5x\).*FREESPACE_MAX_INFLATE_RATIO=<ratio>"):
        check_inflation(3 * size + grace + 1, size, "a.npz", "npz archive")
    with pytest.raises(FreespaceInputError, match=r"\(1,000x\)"):
        check_inflation(1000 * (grace // 100), grace // 100, "a.npz", "npz archive")
    monkeypatch.setenv(MAX_INFLATE_RATIO.env, "1000")
    check_inflation(1000 * (grace // 100), grace // 100, "a.npz", "npz archive")
    monkeypatch.setenv(MAX_NPZ_BYTES.env, str(grace))
    with pytest.raises(FreespaceInputError, match=r"expands to .* FREESPACE_MAX_NPZ_BYTES=<bytes>"):
        check_inflation(grace + 1, grace, "a.npz", "npz archive")


def test_every_limit_is_documented_with_its_default() -> None:
    text = DOC.read_text(encoding="utf-8")
    section = text[text.index("## Resource limits") :]
    section = section[: m.start()] if (m := re.search(r"\n## ", section[3:])) else section
    for limit in LIMITS:
        assert limit.env in section, limit.env
        row = next(line for line in section.splitlines() if limit.env in line and line.startswith("|"))
        assert f"{limit.default:,}" in row, (limit.env, row)
