"""Algorithm tables: the name a configuration field gives (perception.algo, estimation.mapping.algo, ...) ->
the class that implements it.

Each pillar keeps its table in `services/<pillar>/algorithms.py`, which imports the algorithm modules; the
modules themselves never register into each other, so adding an algorithm means one new module and one line
in that table (plus its name in the field's `Literal[...]` in common/config.py, which a unit test checks).

An entry is a class, or a loader for one: "package.module:Class" or a function returning the class.  A loader
runs on first use only, so an expensive import (cv2's HOG people detector) is paid only by a pipeline that
asks for that algorithm.
"""
from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Generic, TypeVar

T = TypeVar("T")

Entry = type | str | Callable[[], type]


class Registry(Generic[T]):
    """`make(name, *args)` -> `cls.from_config(*args)` for the class registered under `name`."""

    def __init__(self, field: str, entries: Mapping[str, Entry]):
        self.field = field                         # the configuration field it serves, for error messages
        self._entries: dict[str, Entry] = dict(entries)

    def names(self) -> tuple[str, ...]:
        return tuple(self._entries)

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def get(self, name: str) -> type[T]:
        """The class registered under `name` (its loader run once); ValueError naming the field if unknown."""
        try:
            entry = self._entries[name]
        except KeyError:
            raise ValueError(f"unknown {self.field} {name!r}; known: {', '.join(self._entries)}") from None
        if isinstance(entry, type):
            return entry
        if isinstance(entry, str):
            module, _, attr = entry.partition(":")
            cls = getattr(importlib.import_module(module), attr)
        else:
            cls = entry()
        self._entries[name] = cls                  # resolved for good: the import is not repeated
        return cls

    def make(self, name: str, *args, **kwargs) -> T:
        return self.get(name).from_config(*args, **kwargs)

    def __repr__(self) -> str:
        return f"Registry({self.field!r}, {list(self._entries)})"
