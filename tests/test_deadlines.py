"""The tests' deadlines scale with LAMP_TEST_DEADLINE_FACTOR."""

import pytest

from tests import deadlines


def test_deadlines_scale_with_the_factor(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(deadlines.FACTOR_VARIABLE, raising=False)
    assert deadlines.seconds(60) == 300
    monkeypatch.setenv(deadlines.FACTOR_VARIABLE, "2.5")
    assert deadlines.seconds(60) == 150
    for bad in ("0", "-1", "nan", "slow"):
        monkeypatch.setenv(deadlines.FACTOR_VARIABLE, bad)
        with pytest.raises(ValueError, match=f"must be a positive number, got '{bad}'"):
            deadlines.seconds(60)
