"""Test helpers: the rules of Foxglove's JSON Schema reader, and ksyn's JSON convention for validators."""

from __future__ import annotations

import jsonschema


def _number_or_null(checker, instance):
    return instance is None or jsonschema.Draft202012Validator.TYPE_CHECKER.is_type(instance, "number")


#: The ksyn JSON convention (docs/wire-format.md): null in a number field is a non-finite value.
KsynValidator = jsonschema.validators.extend(
    jsonschema.Draft202012Validator,
    type_checker=jsonschema.Draft202012Validator.TYPE_CHECKER.redefine("number", _number_or_null))


def validate(instance, schema) -> None:
    KsynValidator(schema).validate(instance)


def foxglove_accepts(schema: dict, path: str = "") -> None:
    """The rules of Foxglove's JSON Schema reader (mcap-support parseJsonSchema): it raises on anything else.

    An object type with properties; each property one of: oneOf of number consts, boolean, string
    (no contentEncoding but base64), number, integer, object (recursively), array of boolean,
    string, number, integer or object (recursively).
    """
    assert schema.get("type") == "object" and isinstance(schema.get("properties"), dict), path
    for name, field in schema["properties"].items():
        where = f"{path}.{name}"
        if isinstance(field.get("oneOf"), list):
            assert all(isinstance(a.get("const"), int | float) for a in field["oneOf"]), where
            continue
        kind = field.get("type")
        assert kind in ("boolean", "string", "number", "integer", "object", "array"), (where, kind)
        if kind == "string":
            assert field.get("contentEncoding") in (None, "base64"), where
        elif kind == "object":
            foxglove_accepts(field, where)
        elif kind == "array":
            item = field.get("items") or {}
            assert item.get("type") in ("boolean", "string", "number", "integer", "object"), (where, item)
            if item["type"] == "object":
                foxglove_accepts(item, where)
            if item["type"] == "string":
                assert "contentEncoding" not in item, where
