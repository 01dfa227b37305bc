"""The Markdown tables' numbers: 4 significant digits, no exponent from 10^4 up (a CO2 sum
beside a spacing), whole numbers bare, NaN empty."""

import math

import pytest

from perl_sumo.analysis.tables import md_value


@pytest.mark.parametrize(
    ("value", "cell"),
    [
        (225743.2, "225743"),
        (-225700.0, "-225700"),
        (22215.7, "22216"),
        (9999.96, "10000"),
        (555.94, "555.9"),
        (13.449, "13.45"),
        (0.1234567, "0.1235"),
        (4.53e-05, "4.53e-05"),
        (12.0, "12"),
        (math.nan, ""),
        (math.inf, "inf"),
        ("mpc+q", "mpc+q"),
    ],
)
def test_md_value(value, cell):
    assert md_value(value) == cell
