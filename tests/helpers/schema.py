"""A checker for the JSON Schema subset that ``sysid/deploy/schemas/bundle.schema.json`` uses."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SCHEMA = ROOT / "sysid/deploy/schemas/bundle.schema.json"


def conforms(value, schema, where="$"):
    """Errors of ``value`` against the JSON Schema subset used by bundle.schema.json.

    (jsonschema is not installed in this environment; this covers the keywords
    the schema uses: type, required, properties, additionalProperties, items,
    minItems, maxItems, enum, const, pattern, minimum, exclusiveMinimum, oneOf.)
    """
    errors = []
    types = {"object": dict, "array": list, "string": str, "null": type(None), "boolean": bool}
    if "type" in schema:
        allowed = schema["type"] if isinstance(schema["type"], list) else [schema["type"]]

        def ok(t):
            if t == "number":
                return isinstance(value, (int, float)) and not isinstance(value, bool)
            if t == "integer":
                return isinstance(value, int) and not isinstance(value, bool)
            return isinstance(value, types[t])

        if not any(ok(t) for t in allowed):
            return [f"{where}: {type(value).__name__} is not {allowed}"]
    if "const" in schema and value != schema["const"]:
        errors.append(f"{where}: {value!r} != {schema['const']!r}")
    if "enum" in schema and value not in schema["enum"]:
        errors.append(f"{where}: {value!r} not in {schema['enum']}")
    if "pattern" in schema and not re.search(schema["pattern"], value):
        errors.append(f"{where}: {value!r} does not match {schema['pattern']}")
    if "minimum" in schema and not value >= schema["minimum"]:
        errors.append(f"{where}: {value} < {schema['minimum']}")
    if "exclusiveMinimum" in schema and not value > schema["exclusiveMinimum"]:
        errors.append(f"{where}: {value} <= {schema['exclusiveMinimum']}")
    if isinstance(value, dict):
        for key in schema.get("required", []):
            if key not in value:
                errors.append(f"{where}: missing {key}")
        props = schema.get("properties", {})
        for key, item in value.items():
            if key in props:
                errors += conforms(item, props[key], f"{where}.{key}")
            elif isinstance(schema.get("additionalProperties"), dict):
                errors += conforms(item, schema["additionalProperties"], f"{where}.{key}")
            elif schema.get("additionalProperties") is False:
                errors.append(f"{where}: unexpected {key}")
    if isinstance(value, list):
        if "minItems" in schema and len(value) < schema["minItems"]:
            errors.append(f"{where}: {len(value)} < {schema['minItems']} items")
        if "maxItems" in schema and len(value) > schema["maxItems"]:
            errors.append(f"{where}: {len(value)} > {schema['maxItems']} items")
        if "items" in schema:
            for i, item in enumerate(value):
                errors += conforms(item, schema["items"], f"{where}[{i}]")
    if "oneOf" in schema:
        matches = [s for s in schema["oneOf"] if not conforms(value, s, where)]
        if len(matches) != 1:
            errors.append(f"{where}: matches {len(matches)} of oneOf")
    return errors
