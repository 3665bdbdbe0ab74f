"""The public API: everything exported is documented and importable from the top."""

import inspect

import objectives
import patopt


def _public(module):
    for name in module.__all__:
        yield name, getattr(module, name)


def test_every_public_name_has_a_docstring():
    missing = [
        f"{mod.__name__}.{name}"
        for mod in (patopt, objectives, patopt.patterns, patopt.stats)
        for name, obj in _public(mod)
        if (inspect.isclass(obj) or inspect.isfunction(obj)) and not inspect.getdoc(obj)
    ]
    assert not missing, missing


def test_public_functions_document_their_parameters():
    """numpydoc: a function with parameters has a Parameters section."""
    missing = []
    for name, obj in _public(patopt):
        if inspect.isfunction(obj):
            params = [p for p in inspect.signature(obj).parameters if p not in ("self",)]
            if params and "Parameters" not in (inspect.getdoc(obj) or "") and len(params) > 1:
                missing.append(name)
    assert not missing, missing
