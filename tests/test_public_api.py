"""The curated public API resolves to the stage functions."""

from __future__ import annotations

import pytest

import photoelastic as pe


@pytest.mark.parametrize("name", [n for n in pe.__all__ if n != "__version__"])
def test_every_public_name_resolves(name):
    obj = getattr(pe, name)
    assert callable(obj)


def test_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError):
        pe.no_such_thing  # noqa: B018
