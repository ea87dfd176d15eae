"""Configuration files: a tree of frozen dataclasses read from YAML and ``--set key=value``
settings, every key and value checked, and written back with each key's meaning.

The tree itself is ``vcrn.navigation.config.Config``: the stages' own dataclasses with their
defaults and comments in code. A file or a setting names only the keys it changes;
``dump_config`` writes every key with its value and meaning (the comment beside the field in
code), and reading that file back gives the same configuration.
"""

from __future__ import annotations

import dataclasses
import difflib
import inspect
import io
import tokenize
import typing
from collections.abc import Iterable, Mapping
from functools import cache
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import ConfigDict, TypeAdapter, ValidationError

from vcrn.errors import InputError

T = TypeVar("T")


class ConfigError(InputError):
    """A configuration file or setting that names no key, or a value of the wrong type or range."""


def load_config(defaults: T, path: Path | None = None, settings: Iterable[str] = ()) -> T:
    """``defaults`` (a frozen dataclass tree), changed by the YAML file at ``path`` and then by each
    ``key=value`` setting (the value read as YAML)."""
    config = defaults
    if path is not None:
        config = _merge(config, _read_mapping(path), str(path), ())
    for setting in settings:
        key, sep, text = setting.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set {setting}: expected key=value, e.g. odometry.min_inliers=30")
        value = yaml.safe_load(text) if text.strip() else None
        tree: dict[str, Any] = {}
        node = tree
        *parents, leaf = key.strip().split(".")
        for name in parents:
            node = node.setdefault(name, {})
        node[leaf] = value
        config = _merge(config, tree, f"--set {setting}", ())
    return config


def dump_config(config: Any) -> str:
    """Every key of ``config`` as YAML, each with its meaning as a comment; ``load_config`` reads
    it back to the same configuration."""
    lines = ["# vcrn configuration: every key with its value; vcrn --config FILE reads it back"]
    _dump(config, 0, lines)
    return "\n".join(lines) + "\n"


def config_keys(config: Any) -> dict[str, tuple[Any, str]]:
    """Every dotted key of a dataclass tree with its value and meaning."""
    out: dict[str, tuple[Any, str]] = {}

    def walk(node: Any, prefix: str) -> None:
        meanings = field_meanings(type(node))
        for f in dataclasses.fields(node):
            value = getattr(node, f.name)
            if dataclasses.is_dataclass(value):
                walk(value, f"{prefix}{f.name}.")
            else:
                out[prefix + f.name] = (value, meanings.get(f.name, ""))

    walk(config, "")
    return out


def _read_mapping(path: Path) -> Mapping[str, Any]:
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read configuration ({exc.strerror or exc})") from exc
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from exc
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a configuration is a mapping of keys, not a {type(data).__name__}")
    return data


def _merge(node: Any, changes: Mapping[str, Any], source: str, path: tuple[str, ...]) -> Any:
    """``node`` (a config dataclass) with ``changes`` applied, every value checked."""
    fields = {f.name: f for f in dataclasses.fields(node)}
    hints = _hints(type(node))
    updates = {}
    for name, value in changes.items():
        key = ".".join((*path, str(name)))
        if name not in fields:
            close = difflib.get_close_matches(str(name), fields, n=1)
            hint = f" (did you mean {'.'.join((*path, close[0]))}?)" if close else ""
            raise ConfigError(f"{source}: unknown key {key}{hint}")
        current = getattr(node, name)
        if dataclasses.is_dataclass(current):
            if not isinstance(value, dict):
                raise ConfigError(f"{source}: {key} is a section of keys, not a value")
            updates[name] = _merge(current, value, source, (*path, name))
            continue
        if isinstance(value, str) and _base_type(hints[name]) is float:
            value = _yaml11_float(value)
        try:
            updates[name] = _adapter(hints[name]).validate_python(value)
        except ValidationError as exc:
            problem = exc.errors()[0]["msg"]
            raise ConfigError(f"{source}: {key}: {problem[0].lower()}{problem[1:]}, got {value!r}") from None
    return dataclasses.replace(node, **updates)


def _base_type(hint: Any) -> Any:
    """``float`` for ``float`` and ``Annotated[float, ...]``."""
    return typing.get_args(hint)[0] if typing.get_origin(hint) is typing.Annotated else hint


def _yaml11_float(text: str) -> float | str:
    """A number YAML 1.1 reads as a string (``1e6``, without a dot) as the float it means."""
    try:
        return float(text)
    except ValueError:
        return text


@cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls, include_extras=True)


@cache
def _adapter(hint: Any) -> TypeAdapter:
    return TypeAdapter(hint, config=ConfigDict(strict=True))


@cache
def field_meanings(cls: type) -> dict[str, str]:
    """Each field's comment in ``cls``'s source: the one on its line, else the lines just above."""
    source = inspect.getsource(cls)
    meanings: dict[str, str] = {}
    above: list[str] = []
    lines = source.splitlines()
    comments = {
        tok.start[0]: tok.string.lstrip("#").strip()
        for tok in tokenize.generate_tokens(io.StringIO(source).readline)
        if tok.type == tokenize.COMMENT
    }
    for number, line in enumerate(lines, start=1):
        stripped = line.strip()
        if stripped.startswith("#"):
            above.append(comments.get(number, ""))
            continue
        name = stripped.split(":", 1)[0]
        if (
            line.startswith("    ")
            and not line.startswith("     ")
            and name.isidentifier()
            and ":" in stripped
        ):
            meaning = comments.get(number) or " ".join(above)
            if meaning:
                meanings[name] = meaning
        above = []
    return meanings


def _dump(node: Any, depth: int, lines: list[str]) -> None:
    indent = "  " * depth
    meanings = field_meanings(type(node))
    for f in dataclasses.fields(node):
        value = getattr(node, f.name)
        meaning = meanings.get(f.name, "")
        comment = f"  # {meaning}" if meaning else ""
        if dataclasses.is_dataclass(value):
            lines.append(f"{indent}{f.name}:{comment}")
            _dump(value, depth + 1, lines)
        else:
            text = yaml.safe_dump(value, default_flow_style=True).strip()
            text = text.removesuffix("\n...").removesuffix("...").strip()
            lines.append(f"{indent}{f.name}: {text}{comment}")
