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


def test_the_stub_lists_every_facade_name_from_its_module():
    # photoelastic/__init__.pyi is what editors and mypy see: it must match the lazy table
    import ast
    from pathlib import Path

    stub = ast.parse((Path(pe.__file__).with_suffix(".pyi")).read_text())
    seen = {}
    for node in stub.body:
        if isinstance(node, ast.ImportFrom) and node.module != "__future__":
            for a in node.names:
                seen[a.asname] = (node.module.removeprefix("photoelastic."), a.name)
    assert seen == pe._API


def test_analyse_frame_and_read_frame_outputs_are_public():
    assert pe.analyse_frame.__module__ == "photoelastic.pipeline.stages"
    assert pe.read_frame_outputs.__module__ == "photoelastic.pipeline.frame"
    assert pe.FrameData.__module__ == "photoelastic.data"
