"""The model registry: ``[model] type = "name"`` in a config maps to a model class.

A model class registers itself with :func:`register_model`; its config schema (the keys
allowed in ``[model]``, which are required and what kind of value each takes) comes
from its dataclass fields, so adding a model touches one place::

    @register_model("ring", kinds={"blade_dofs": "ints"})
    @dataclass(frozen=True, kw_only=True, eq=False)
    class RingDisc(BladedDiscModel):
        ...
"""

from __future__ import annotations

import dataclasses

__all__ = ["MODEL_TYPES", "ModelSchema", "register_model", "model_schema"]

#: Value kinds a ``[model]`` key may take.
KINDS = ("int", "float", "str", "bool", "ints", "floats", "matrix", "table", "model", "mesh")

#: Registered model classes by config name, in registration order.
MODEL_TYPES: dict[str, type] = {}
_SCHEMAS: dict[str, ModelSchema] = {}


@dataclasses.dataclass(frozen=True)
class ModelSchema:
    """The ``[model]`` keys of one model type.

    Attributes
    ----------
    name : str
        The config's ``type``.
    cls : type
    kinds : dict of str to str
        Key -> value kind (one of :data:`KINDS`), in field order.
    required : tuple of str
        Keys without a default.
    """

    name: str
    cls: type
    kinds: dict
    required: tuple


def _kind_of(annotation: str) -> str:
    a = str(annotation).replace(" ", "")
    base = a.split("|")[0]
    return {"int": "int", "float": "float", "str": "str", "bool": "bool"}.get(base, "matrix")


def register_model(name: str, *, kinds: dict | None = None, exclude=()):
    """Class decorator registering a model dataclass under a config ``type`` name.

    Parameters
    ----------
    name : str
        The ``[model] type`` that builds this class.
    kinds : dict of str to str, optional
        Value kinds for fields whose annotation does not say (array fields are
        ``"matrix"`` unless named here as ``"ints"`` or ``"floats"``).
    exclude : sequence of str
        Fields that a config cannot set.
    """
    kinds = dict(kinds or {})

    def decorate(cls):
        schema_kinds, required = {}, []
        for f in dataclasses.fields(cls):
            if not f.init or f.name.startswith("_") or f.name in exclude:
                continue
            kind = kinds.get(f.name, _kind_of(f.type))
            if kind not in KINDS:
                raise ValueError(f"unknown value kind {kind!r} for {cls.__name__}.{f.name}")
            schema_kinds[f.name] = kind
            no_default = f.default is dataclasses.MISSING
            if no_default and f.default_factory is dataclasses.MISSING:
                required.append(f.name)
        MODEL_TYPES[name] = cls
        _SCHEMAS[name] = ModelSchema(name, cls, schema_kinds, tuple(required))
        return cls

    return decorate


def model_schema(name: str) -> ModelSchema:
    """The schema of a registered model type (``KeyError`` if unknown)."""
    return _SCHEMAS[name]
