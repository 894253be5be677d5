"""A configuration made of several TOML files, each overriding the ones before it (a session's
``session.toml``, then a trial's ``trial.toml``): the tables are merged key by key, every path
is made absolute against its own file's folder first, and a message names the file (and line)
the key came from."""

from __future__ import annotations

import copy
import dataclasses
import os
import typing
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from twistcap.config.toml import ConfigError, Where, _is_section, from_dict, key_lines
from twistcap.options import PATH, field_types
from twistcap.textfiles import read_toml_text


@dataclass(frozen=True)
class Layer:
    """One file of a layered configuration: its relative paths are taken from ``base``, and
    those of the ``[input]`` table from ``input_base`` when it is given (a session's files
    name each trial's own videos)."""

    path: Path
    base: Path
    input_base: Path | None = None


class LayeredWhere(Where):
    """:class:`Where` over several files: a key's message names the last file that sets it (or
    its table), else the first file."""

    def __init__(self, files: Sequence[tuple[Path, dict[tuple[str, ...], int]]],
                 table: tuple[str, ...] = ()) -> None:  # fmt: skip
        self.files = list(files)
        super().__init__(*self.files[0], table)

    def below(self, *keys: str) -> LayeredWhere:
        return LayeredWhere(self.files, self.table + keys)

    def error(self, key: str, message: str) -> Any:
        full = self.table + tuple(k for k in key.split(".") if k)
        best, depth = self.files[0], 0
        for path, lines in self.files:  # the deepest match, the later file on a tie
            d = next((i for i in range(len(full), 0, -1) if full[:i] in lines), 0)
            if d >= depth and d > 0:
                best, depth = (path, lines), d
        return Where(*best, self.table).error(key, message)


def _absolute_paths(cls: type, data: dict[str, Any], base: Path, input_base: Path | None,
                    top: bool = True) -> None:  # fmt: skip
    """Make every path option in ``data`` (a table of ``cls``) absolute, in place."""
    hints = field_types(cls)
    for f in dataclasses.fields(cls):
        raw = data.get(f.name)
        tp = hints[f.name]
        here = input_base if top and f.name == "input" and input_base else base
        if _is_section(tp) and isinstance(raw, dict):
            _absolute_paths(tp, raw, here, None, top=False)
        elif typing.get_origin(tp) is dict and isinstance(raw, dict):
            item = typing.get_args(tp)[1]
            for value in raw.values():
                if _is_section(item) and isinstance(value, dict):
                    _absolute_paths(item, value, here, None, top=False)
        else:
            kind, keywords = f.metadata.get(PATH, ("", ()))
            if kind and isinstance(raw, str) and raw and raw not in keywords and "://" not in raw:
                data[f.name] = os.path.normpath(os.path.join(here.absolute(),
                                                             os.path.expanduser(raw)))  # fmt: skip


def merged(under: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``over``'s keys on ``under``'s, tables merged key by key (neither is changed)."""
    out = copy.deepcopy(under)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merged(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def load_layers(layers: Sequence[Layer], cls: type, extra: dict[str, Any] | None = None) -> Any:
    """``cls`` from ``layers`` merged in order (later files win) over ``extra`` (values for keys
    no file sets, e.g. a calibration found in a folder); ``ConfigError`` naming the file."""
    data: dict[str, Any] = {}
    files = []
    for layer in layers:
        text, table = read_toml_text(layer.path, "configuration file", ConfigError)
        _absolute_paths(cls, table, layer.base, layer.input_base)
        data = merged(data, table)
        files.append((layer.path, key_lines(text)))
    if extra:
        data = merged(extra, data)
    return from_dict(cls, data, LayeredWhere(files), Path("/"))
