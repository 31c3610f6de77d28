"""The block-style YAML subset that `yaml.safe_dump` writes, for machines without PyYAML.

The device script reads the long run's resolved `config.yaml` (written by
`training.config.save_config`, i.e. `yaml.safe_dump(cfg, sort_keys=False)`) and the
trainer writes one back. Where PyYAML is installed it is used; where it is missing,
`install_if_missing` registers this module as `yaml`, so `training.config` imports and
works unchanged. Only what safe_dump produces is understood: nested block mappings and
sequences, plain and quoted scalars, empty `[]` / `{}` and JSON-like flow lists. Anything
else (anchors, tags, multi-line scalars) raises `YAMLError` instead of being misread.
Scalars resolve as PyYAML (YAML 1.1) resolves them: `1e-6` stays a string, `1.0e-06`
is a float, `yes` is true.
"""

from __future__ import annotations

import json
import math
import re
import sys
import types
from typing import Any

_BOOL = {k: True for k in ("yes", "Yes", "YES", "true", "True", "TRUE", "on", "On", "ON")}
_BOOL.update({k: False for k in ("no", "No", "NO", "false", "False", "FALSE", "off", "Off",
                                  "OFF")})
_NULL = ("", "~", "null", "Null", "NULL")
_INT = re.compile(r"^[-+]?(0|[1-9][0-9_]*)$")
_FLOAT = re.compile(r"^[-+]?([0-9][0-9_]*)?\.[0-9_]*([eE][-+][0-9]+)?$")
_SPECIAL_FLOAT = {".inf": math.inf, "+.inf": math.inf, "-.inf": -math.inf, ".nan": math.nan}
_PLAIN_SAFE = re.compile(r"^[A-Za-z_/][A-Za-z0-9_./+\-]*$")


class YAMLError(ValueError):
    """Text outside the supported subset, or malformed."""


# --------------------------------------------------------------------------- loading
def safe_load(text: str) -> Any:
    """Parse `text` (str or bytes) as PyYAML's safe_load would parse safe_dump's output."""
    if isinstance(text, bytes):
        text = text.decode()
    lines = []
    for raw in text.splitlines():
        if "\t" in raw[: len(raw) - len(raw.lstrip())]:
            raise YAMLError(f"tab in indentation: {raw!r}")
        body = raw.strip()
        if not body or body.startswith("#") or body in ("---", "..."):
            continue
        lines.append([len(raw) - len(raw.lstrip(" ")), body])
    if not lines:
        return None
    value, end = _block(lines, 0, lines[0][0])
    if end != len(lines):
        raise YAMLError(f"unexpected line: {lines[end][1]!r}")
    return value


def _is_item(body: str) -> bool:
    return body == "-" or body.startswith("- ")


def _block(lines: list[list], i: int, indent: int) -> tuple[Any, int]:
    if len(lines[i][1]) and _is_item(lines[i][1]):
        return _sequence(lines, i, indent)
    if _split_key(lines[i][1]) is None:  # a lone scalar document
        return _scalar(lines[i][1]), i + 1
    return _mapping(lines, i, indent)


def _child(lines: list[list], i: int, indent: int, same_ok: bool) -> tuple[Any, int]:
    """The value of a key / item whose text ended at ':' / '-': the block below it."""
    if i < len(lines):
        nxt_indent, body = lines[i]
        if nxt_indent > indent or (same_ok and nxt_indent == indent and _is_item(body)):
            return _block(lines, i, nxt_indent)
    return None, i


def _mapping(lines: list[list], i: int, indent: int) -> tuple[dict, int]:
    out: dict[str, Any] = {}
    while i < len(lines) and lines[i][0] == indent and not _is_item(lines[i][1]):
        kv = _split_key(lines[i][1])
        if kv is None:
            raise YAMLError(f"expected 'key: value', got {lines[i][1]!r}")
        key, rest = kv
        if key in out:
            raise YAMLError(f"duplicate key {key!r}")
        if rest:
            out[key], i = _scalar(rest), i + 1
        else:
            out[key], i = _child(lines, i + 1, indent, same_ok=True)
    if i < len(lines) and lines[i][0] > indent:
        raise YAMLError(f"bad indentation: {lines[i][1]!r}")
    return out, i


def _sequence(lines: list[list], i: int, indent: int) -> tuple[list, int]:
    out: list[Any] = []
    while i < len(lines) and lines[i][0] == indent and _is_item(lines[i][1]):
        rest = lines[i][1][1:].lstrip(" ")
        if not rest:
            value, i = _child(lines, i + 1, indent, same_ok=False)
        elif _is_item(rest) or _split_key(rest) is not None:
            # "- key: v" / "- - v": a mapping / sequence that starts on this line
            lines[i] = [indent + (len(lines[i][1]) - len(rest)), rest]
            value, i = _block(lines, i, lines[i][0])
        else:
            value, i = _scalar(rest), i + 1
        out.append(value)
    return out, i


def _split_key(body: str) -> tuple[str, str] | None:
    """('key', 'rest') of 'key: rest' / 'key:'; None when `body` is no mapping entry."""
    if body[:1] in ("'", '"'):
        quote = body[0]
        end = body.find(quote, 1)
        while quote == "'" and end != -1 and body[end + 1: end + 2] == "'":
            end = body.find(quote, end + 2)
        if end == -1 or not (body[end + 1:] == ":" or body[end + 1: end + 3] == ": "):
            return None
        return str(_scalar(body[: end + 1])), body[end + 2:].strip()
    m = re.match(r"^([^\s:#'\"\[\]{},&*!|>%@`][^:#]*?):( |$)", body)
    if not m:
        return None
    return m.group(1), body[m.end():].strip()


def _scalar(text: str) -> Any:
    text = text.strip()
    if text.startswith("'"):
        if len(text) < 2 or not text.endswith("'"):
            raise YAMLError(f"unterminated quoted string: {text!r}")
        return text[1:-1].replace("''", "'")
    if text.startswith('"'):
        try:
            return json.loads(text)
        except ValueError:
            raise YAMLError(f"unsupported double-quoted string: {text!r}") from None
    if text[:1] in "[{":
        try:
            return json.loads(text)
        except ValueError:
            raise YAMLError(f"unsupported flow collection: {text!r}") from None
    if text[:1] in "&*!|>%@`" or " #" in text:
        raise YAMLError(f"unsupported YAML construct: {text!r}")
    if text in _NULL:
        return None
    if text in _BOOL:
        return _BOOL[text]
    if _INT.match(text):
        return int(text.replace("_", ""))
    if _FLOAT.match(text) and any(c.isdigit() for c in text):
        return float(text.replace("_", ""))
    if text in _SPECIAL_FLOAT:
        return _SPECIAL_FLOAT[text]
    return text


# --------------------------------------------------------------------------- dumping
def safe_dump(data: Any, stream: Any = None, sort_keys: bool = True, **_: Any) -> str | None:
    """Block-style YAML of dicts, lists and scalars that PyYAML and `safe_load` read back
    as `data` (floats written with a '.', ambiguous strings quoted)."""
    lines: list[str] = []
    _dump(data, 0, lines, sort_keys)
    text = "\n".join(lines) + "\n"
    if stream is not None:
        stream.write(text)
        return None
    return text


def _dump(data: Any, indent: int, lines: list[str], sort_keys: bool) -> None:
    pad = " " * indent
    if isinstance(data, dict) and data:
        for key in (sorted(data) if sort_keys else data):
            value = data[key]
            head = f"{pad}{_dump_scalar(str(key))}:"
            if isinstance(value, dict) and value:
                lines.append(head)
                _dump(value, indent + 2, lines, sort_keys)
            elif isinstance(value, list) and value:
                lines.append(head)
                _dump(value, indent, lines, sort_keys)  # safe_dump's "- " at the key's indent
            else:
                lines.append(f"{head} {_dump_scalar(value)}")
    elif isinstance(data, list) and data:
        for item in data:
            if isinstance(item, (dict, list)) and item:
                sub: list[str] = []
                _dump(item, indent + 2, sub, sort_keys)
                sub[0] = f"{pad}- {sub[0][indent + 2:]}"
                lines.extend(sub)
            else:
                lines.append(f"{pad}- {_dump_scalar(item)}")
    else:
        lines.append(f"{pad}{_dump_scalar(data)}")


def _dump_scalar(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return ".nan"
        if math.isinf(value):
            return ".inf" if value > 0 else "-.inf"
        text = repr(value)
        if "." not in text and "e" in text:  # 1e-06 -> 1.0e-06 (PyYAML's float form)
            text = text.replace("e", ".0e", 1)
        return text
    if isinstance(value, dict):
        return "{}"
    if isinstance(value, list):
        return "[]"
    text = str(value)
    if _PLAIN_SAFE.match(text) and _scalar(text) == text:
        return text
    return "'" + text.replace("'", "''") + "'"


# --------------------------------------------------------------------------- the shim
def install_if_missing() -> bool:
    """Register this module as `yaml` when PyYAML cannot be imported; True if it did."""
    try:
        import yaml  # noqa: F401
    except ImportError:
        shim = types.ModuleType("yaml")
        shim.__doc__ = "PyYAML stand-in: benchmarks/device_kit/yaml_compat.py"
        shim.safe_load = safe_load
        shim.safe_dump = safe_dump
        shim.YAMLError = YAMLError
        sys.modules["yaml"] = shim
        return True
    return False
