"""Every numeric field of `TrainConfig` and of every config nested in it declares its range, and a value
outside it gives a ValueError naming the field, the value and the range. The fields are found by
reflection over the dataclasses, so a new numeric field without a declared range fails here."""

from __future__ import annotations

import dataclasses
import math
import types
import typing

import pytest

from curiofly.config import RANGE, Range, numeric_fields
from curiofly.train.config import TrainConfig


def _configs(root: type) -> list[type]:
    """``root`` and every dataclass its fields can hold (through unions and tuples), depth first."""
    found: list[type] = []

    def visit(tp: object) -> None:
        if typing.get_origin(tp) in (typing.Union, types.UnionType, tuple):
            for arg in typing.get_args(tp):
                visit(arg)
        elif isinstance(tp, type) and dataclasses.is_dataclass(tp) and tp not in found:
            found.append(tp)
            for hint in typing.get_type_hints(tp).values():
                visit(hint)

    visit(root)
    return found


CONFIGS = _configs(TrainConfig)
FIELDS = [(cls, f, integer, length) for cls in CONFIGS for f, integer, _, length in numeric_fields(cls)]


def _outside(declared: Range, integer: bool) -> list[float]:
    """Values just outside ``declared``, plus the wrong kinds (NaN, inf, a float for an int field)."""
    values: list[float] = []
    ends = ((declared.low, declared.low_closed, -1), (declared.high, declared.high_closed, 1))
    for end, closed, step in ends:
        if math.isfinite(end):
            values.append(end + step if closed else end)
        elif not integer:
            values.append(end)  # an open infinite end: inf itself is out
    values += [0.5] if integer else [math.nan]
    return values


def test_the_reflection_sees_every_config() -> None:
    names = {cls.__name__ for cls in CONFIGS}
    assert names >= {
        "TrainConfig", "PPOAlgo", "PPOConfig", "NetConfig", "ICMConfig", "HCMConfig", "SACAlgo", "SACConfig",
        "L2FCConfig", "HoverConfig", "MotorLayerConfig", "SimConfig", "VehicleConfig", "OutputConfig",
    }  # fmt: skip
    assert len(FIELDS) > 150


IDS = [f"{c.__name__}.{f.name}" for c, f, _, _ in FIELDS]


@pytest.mark.parametrize(("cls", "field"), [(c, f) for c, f, _, _ in FIELDS], ids=IDS)
def test_every_numeric_field_declares_its_range(cls: type, field: dataclasses.Field) -> None:
    declared = field.metadata.get(RANGE)
    assert isinstance(declared, Range), f"{cls.__name__}.{field.name} has no declared range: use ranged()"


@pytest.mark.parametrize(("cls", "field", "integer", "length"), FIELDS, ids=IDS)
def test_a_value_out_of_range_names_the_field_the_value_and_the_range(
    cls: type, field: dataclasses.Field, integer: bool, length: int | None
) -> None:
    declared = field.metadata[RANGE]
    default = getattr(cls(), field.name)
    for bad in _outside(declared, integer):
        value = bad if length is None else (bad, *default[1:])
        with pytest.raises(ValueError) as caught:
            dataclasses.replace(cls(), **{field.name: value})
        message = str(caught.value)
        assert f"{cls.__name__}.{field.name}" in message, message
        assert repr(value) in message, message
        assert str(declared) in message, message


def test_a_numeric_field_without_a_range_is_refused() -> None:
    @dataclasses.dataclass(frozen=True)
    class Unranged:
        rate: float = 0.5

        def __post_init__(self) -> None:
            from curiofly.config import check_ranges

            check_ranges(self)

    with pytest.raises(TypeError, match=r"Unranged.rate is numeric but declares no range"):
        Unranged()
