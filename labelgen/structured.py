"""Strict structured configs: YAML + `--set a.b=value` overrides into (nested, frozen) dataclasses.

Unknown keys fail listing the valid ones; values are type-checked against the field annotations.
"""
from __future__ import annotations

import dataclasses
import math
import types
import typing
from pathlib import Path

import yaml

from .errors import ConfigError


def _coerce(value, annotation, where: str):
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        if value is None:
            return None
        inner = [a for a in typing.get_args(annotation) if a is not type(None)]
        return _coerce(value, inner[0], where)
    if dataclasses.is_dataclass(annotation):
        return _section(value, lambda data, where: annotation, where)
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where} must be a list, got {value!r}")
        args = typing.get_args(annotation)
        if origin is tuple and len(args) > 1 and args[1] is not Ellipsis:
            if len(value) != len(args):
                raise ConfigError(f"{where} needs {len(args)} values, got {value!r}")
            return tuple(_coerce(v, a, where) for v, a in zip(value, args))
        items = [_coerce(v, args[0], where) for v in value] if args else list(value)
        return tuple(items) if origin is tuple else items
    if annotation is typing.Any:
        return value
    if origin is typing.Literal:
        allowed = typing.get_args(annotation)
        if value not in allowed or isinstance(value, bool) != any(isinstance(a, bool) for a in allowed):
            raise ConfigError(f"{where}={value!r} is not one of {list(allowed)}", kind="bad_value")
        return value
    if annotation is float and isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{where} must be a finite number, got {value!r}", kind="bad_value")
    if annotation is float and isinstance(value, str):
        try:  # YAML 1.1 reads 1e-3 (no dot) as a string
            number = float(value)
        except ValueError:
            raise ConfigError(f"{where} must be a number, got {value!r}") from None
        return _coerce(number, float, where)
    checks = {bool: ((bool,), "true or false"), int: ((int,), "an integer"), float: ((int, float), "a number"),
              str: ((str,), "a string")}
    if annotation not in checks:
        raise TypeError(f"unsupported config annotation {annotation!r} at {where}")
    types_, wanted = checks[annotation]
    if not isinstance(value, types_) or (annotation is not bool and isinstance(value, bool)):
        raise ConfigError(f"{where} must be {wanted}, got {value!r}")
    return float(value) if annotation is float else value


def _section(value, variant, where: str):
    """A section whose keys depend on one of its values (input.kind): field metadata "variant", a function
    (mapping, where) -> dataclass, names the class to build."""
    if not isinstance(value, dict):
        raise ConfigError(f"{where} must be a mapping of keys, got {value!r}")
    return build(variant(value, where), value, where)


def build(cls, data: dict, where: str = ""):
    """Instantiate dataclass `cls` from a mapping, recursively; unknown keys raise ConfigError. A field with
    metadata {"variant": fn} is built as the class fn(mapping, where) returns."""
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.init]
    unknown = sorted(set(data) - set(names))
    if unknown:
        prefix = f"{where}." if where else ""
        section = f"{where} with kind={data['kind']}" if "kind" in names and "kind" in data else where
        raise ConfigError(f"unknown config key(s) {[prefix + k for k in unknown]}",
                          hint=f"valid keys of {section}: {', '.join(names)}" if where
                          else f"valid sections: {', '.join(names)}", kind="unknown_key")
    variants = {f.name: f.metadata["variant"] for f in dataclasses.fields(cls) if "variant" in f.metadata}
    kwargs = {k: _section(v, variants[k], f"{where}.{k}" if where else k) if k in variants
              else _coerce(v, hints[k], f"{where}.{k}" if where else k) for k, v in data.items()}
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"invalid {where or cls.__name__}: {err}") from None


def parse_overrides(items) -> dict:
    """['a.b=1', 'c=x'] -> {'a': {'b': 1}, 'c': 'x'} (values parsed as YAML)."""
    tree: dict = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"bad --set {item!r}", hint="use --set section.key=value, e.g. output.long_side=800")
        node = tree
        parts = key.strip().split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"--set {item!r} sets inside a value that is not a section")
        node[parts[-1]] = _parse_value(raw, key.strip())
    return tree


def _parse_value(raw: str, key: str):
    """One --set value as YAML; ConfigError naming the key when YAML cannot parse it."""
    try:
        return yaml.safe_load(raw)
    except (yaml.YAMLError, RecursionError) as err:
        problem = "nested too deeply" if isinstance(err, RecursionError) else str(err).splitlines()[0]
        raise ConfigError(f"--set {key}={raw!r}: not a YAML value ({problem})", kind="bad_value",
                          hint="quote strings with special characters: --set 'key=\"text\"'; lists as [1, 2]") from None


def merge(base: dict, extra: dict) -> dict:
    """Recursive dict merge, extra wins."""
    out = dict(base)
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out


def load_structured(cls, path=None, overrides=(), extra: dict | None = None):
    """Defaults of dataclass `cls` < the YAML file at `path` < `extra` < `section.key=value` overrides.
    Errors from the file name it; those of an override (the file alone builds) name --set."""
    document = merge(read_yaml(path) if path is not None else {}, extra or {})
    overridden = merge(document, parse_overrides(overrides))
    try:
        return build(cls, overridden)
    except ConfigError as err:
        if err.path or (path is None and not overrides):
            raise
        if overrides and _builds(cls, document):
            raise ConfigError(f"in --set: {err.message}", hint=err.hint, kind=err.kind) from None
        raise ConfigError(err.message, path=path, hint=err.hint, kind=err.kind) from None


def _builds(cls, document: dict) -> bool:
    try:
        build(cls, document)
    except ConfigError:
        return False
    return True


def read_yaml(path) -> dict:
    """A YAML mapping from a file, with a ConfigError naming the file on any problem."""
    path = Path(path)
    if path.exists() and not path.is_file():  # a FIFO would block the read
        raise ConfigError("a config file must be a regular file", path=path)
    try:
        document = yaml.safe_load(path.read_text()) or {}
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
        raise ConfigError(f"cannot read config: {err}", path=path) from None
    except RecursionError:
        raise ConfigError("cannot read config: nested too deeply", path=path) from None
    if not isinstance(document, dict):
        raise ConfigError("a config file must be a mapping of sections", path=path)
    return document


def to_plain(config) -> dict:
    """Dataclass -> JSON-ready dict (tuples become lists)."""
    def plain(value):
        if isinstance(value, dict):
            return {k: plain(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [plain(v) for v in value]
        return value
    return plain(dataclasses.asdict(config))
