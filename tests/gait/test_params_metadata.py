"""Every parameter field of eed.gait carries symbol, unit and source (eed.params.param)."""

import dataclasses

import pytest

from eed.gait.control_space import ControlSpaceParams
from eed.gait.controller import HoldGains
from eed.gait.reference import SwingReferenceParams
from eed.params import describe


@pytest.mark.parametrize("cls", [SwingReferenceParams, HoldGains, ControlSpaceParams])
def test_fields_have_symbol_unit_source(cls):
    rows = describe(cls())
    assert len(rows) == len(dataclasses.fields(cls)) > 0
    for row in rows:
        assert row["symbol"] and row["unit"] and len(row["source"]) > 20, row
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(cls(), rows[0]["name"], 0.0)
