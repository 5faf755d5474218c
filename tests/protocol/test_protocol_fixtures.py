"""Byte fixtures: bytes written by earlier versions must still decode to the same values."""
from __future__ import annotations

from pathlib import Path

import msgspec
import numpy as np
import pytest
from protocol_samples import samples

from protocol import MESSAGE_TYPES, SCHEMA_VERSION, Array, decode, encode
from protocol.codec import BY_NAME

FIXTURES = Path(__file__).resolve().parent / "fixtures"
ALL = sorted(FIXTURES.glob("*.bin"))


def _type_and_version(path: Path) -> tuple[str, int]:
    name, version = path.stem.rsplit("_v", 1)
    return name, int(version)


def test_every_type_has_a_fixture_for_the_current_schema_version():
    have = {_type_and_version(p) for p in ALL}
    missing = [t.__name__ for t in MESSAGE_TYPES if (t.__name__, SCHEMA_VERSION) not in have]
    assert not missing, f"run tests/protocol/make_fixtures.py for {missing}"


@pytest.mark.parametrize("path", ALL, ids=[p.name for p in ALL])
def test_fixture_decodes_to_the_sample_values(path):
    name, version = _type_and_version(path)
    msg = decode(path.read_bytes(), BY_NAME[name])
    want = samples()[name]
    assert msg.schema_version == version
    defaults = {f.name: f.default for f in msgspec.structs.fields(type(msg))}
    for field in type(msg).__struct_fields__:
        got, exp = getattr(msg, field), getattr(want, field)
        if field == "schema_version":
            continue
        if type(msg).SINCE.get(field, 1) > version:  # appended after these bytes were written
            assert got == defaults[field], field
            continue
        if isinstance(got, Array):
            np.testing.assert_array_equal(got.numpy(), exp.numpy())
        else:
            assert got == exp, field


@pytest.mark.parametrize("path", [p for p in ALL if _type_and_version(p)[1] == SCHEMA_VERSION],
                         ids=lambda p: p.name)
def test_current_encoding_is_byte_identical_to_the_fixture(path):
    """Changing a type without bumping SCHEMA_VERSION (and adding fixtures) fails here."""
    name, _ = _type_and_version(path)
    assert encode(samples()[name]) == path.read_bytes()


def test_appended_fields_name_a_version_after_the_first_and_not_after_the_current():
    for type_ in MESSAGE_TYPES:
        assert set(type_.SINCE) <= set(type_.__struct_fields__), type_.__name__
        assert all(1 < v <= SCHEMA_VERSION for v in type_.SINCE.values()), type_.__name__


def test_hand_checked_values_of_one_fixture():
    """Independent of protocol_samples.py: values typed by hand from the sample definition."""
    msg = decode((FIXTURES / "ContactForces_v1.bin").read_bytes(), BY_NAME["ContactForces"])
    assert (msg.seq, msg.step, msg.sim_time, msg.stamp_ns, msg.n_nodes) == (7, 125, 0.125, 123_456_789_000, 5)
    assert msg.node.numpy().tolist() == [2, 3, 4]
    assert msg.force_W.numpy()[2].tolist() == [0.0, -0.02, 0.125]
