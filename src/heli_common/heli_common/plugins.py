"""Third-party catalogue entries through entry points, and the lookup of an entry by name: the one discovery
and lookup both catalogues use (estimators, ``heli_estimator.core.registry``; controllers,
``heli_controller.core.catalogue``)."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from importlib import metadata
from typing import Any, Protocol, TypeVar


class _Named(Protocol):
    @property
    def name(self) -> str: ...


E = TypeVar("E", bound=_Named)


def discover_entries(
    group: str,
    builtins: Mapping[str, Any],
    entry_type: type[E],
    kind: str,
    error: type[Exception],
    entry_points: Iterable[metadata.EntryPoint] | None = None,
) -> dict[str, E]:
    """The ``entry_type`` entries of the entry-point ``group`` (installed distributions unless
    ``entry_points`` is given); a point that replaces a built-in, fails to load, is not an ``entry_type`` (or a
    callable returning one) or names another entry raises ``error`` naming it."""
    found: dict[str, E] = {}
    points = metadata.entry_points(group=group) if entry_points is None else entry_points
    article = "an" if entry_type.__name__[0] in "AEIOU" else "a"
    for point in points:
        where = f"{kind} entry point {point.name!r} ({point.value})"
        if point.name in builtins:
            raise error(f"{where} would replace a built-in {kind}")
        try:
            loaded = point.load()
        except (ImportError, AttributeError) as exc:
            raise error(f"{where} failed to load: {exc}") from exc
        entry = loaded() if callable(loaded) and not isinstance(loaded, entry_type) else loaded
        if not isinstance(entry, entry_type):
            raise error(f"{where} is not {article} {entry_type.__name__} (got {type(entry).__name__})")
        name = entry.name
        if name != point.name:
            raise error(f"{kind} entry point {point.name!r} names its entry {name!r}")
        found[name] = entry
    return found


def lookup_entry(name: str, builtins: Mapping[str, E], discover: Callable[[], Mapping[str, E]], kind: str) -> E:
    """The entry named ``name``: a built-in, else a third-party one (``discover()`` runs only then); an unknown
    name is a ValueError listing the known ones."""
    entry = builtins.get(name)
    if entry is None:
        plugins = discover()
        entry = plugins.get(name)
        if entry is None:
            raise ValueError(f"unknown {kind} {name!r}; known: {sorted({**builtins, **plugins})}")
    return entry
