"""tools.toml_text: what it writes, tomllib reads back unchanged."""

from __future__ import annotations

import tomllib

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tools.toml_text import dumps

keys = st.text(min_size=1, max_size=8)
scalars = st.one_of(
    st.booleans(), st.integers(-(2**63), 2**63 - 1), st.floats(allow_nan=False, allow_infinity=False), st.text()
)
values = st.one_of(scalars, st.lists(scalars, max_size=4))
tables = st.recursive(
    st.dictionaries(keys, values, max_size=4),
    lambda inner: st.dictionaries(keys, st.one_of(values, inner, st.lists(inner, min_size=1, max_size=2)), max_size=4),
    max_leaves=12,
)


@given(tables)
def test_round_trip(table):
    assert tomllib.loads(dumps(table)) == table


def test_a_robot_file_reads_as_written():
    table = {
        "fleet": "fleet.toml",
        "robot": {"id": 1, "name": "omni-1"},
        "comms": {"listen": [], "connect": ["tcp/127.0.0.1:7447"], "multicast_scouting": False},
        "schedule": [{"shape": "triangle"}, {"shape": "column", "windows": {"2.p": [6.2, 7.7]}}],
    }
    text = dumps(table)
    assert text.startswith('fleet = "fleet.toml"\n\n[robot]\nid = 1\n')
    assert '"2.p" = [6.2, 7.7]' in text
    assert tomllib.loads(text) == table


@pytest.mark.parametrize("value", [float("nan"), float("inf"), object()])
def test_values_toml_cannot_hold_are_refused(value):
    with pytest.raises((ValueError, TypeError)):
        dumps({"x": value})
