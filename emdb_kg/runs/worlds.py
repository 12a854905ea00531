"""Worlds by name: the entry-point group ``emdb_kg.worlds``, as rdflib finds its stores.

A world is named ``NAME`` or ``NAME:ARGUMENT`` (``fruit-shop``,
``gym:FrozenLake-v1``). ``NAME`` is an entry point of the group
``emdb_kg.worlds``, which any installed package can add to its metadata::

    [project.entry-points."emdb_kg.worlds"]
    corridor = "my_package.worlds:make_corridor"

The entry point is a factory ``factory(argument, *, trials, **options) ->
World``: ``argument`` is the text after the colon (or None), ``trials`` the
run's length (a world with a curriculum spreads it over them), ``options``
the ``--world-option KEY=VALUE`` pairs, as strings. emdb-kg registers its own
worlds the same way (see ``pyproject.toml``).
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Callable, Iterable, Mapping
from importlib.metadata import EntryPoint, entry_points
from typing import Any

from emdb_kg.errors import ConfigError, EmdbError, InputError, WorldError, one_line
from emdb_kg.loop.world import World, check_world

__all__ = ["GROUP", "import_modules", "make_world", "world_names"]

GROUP = "emdb_kg.worlds"
"""The entry-point group of world factories."""


def _entry_points() -> dict[str, EntryPoint]:
    return {ep.name: ep for ep in entry_points(group=GROUP)}


def world_names() -> list[str]:
    """The names of every registered world, sorted."""
    return sorted(_entry_points())


def import_modules(modules: Iterable[str]) -> None:
    """Import each module (a user's package that registers Gymnasium envs on import)."""
    for module in modules:
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise InputError(f"cannot import world module {module!r}: {exc}") from exc
        except Exception as exc:  # the module's own code failed: WorldError keeps its traceback
            raise WorldError(f"world module {module!r} raised at import: {one_line(exc)}") from exc


def make_world(spec: str, *, trials: int, options: Mapping[str, str] | None = None) -> World:
    """The world named ``spec`` (``NAME`` or ``NAME:ARGUMENT``) for a run of ``trials``.

    Raises ConfigError for an unknown name, an option the world does not take,
    or a world that does not serve the loop (:func:`~emdb_kg.loop.world.check_world`);
    WorldError, caused by what was raised, for a plug-in that raises as it is imported
    or as its factory makes the world.
    """
    name, _, argument = spec.partition(":")
    found = _entry_points().get(name)
    if found is None:
        known = ", ".join(world_names()) or "none (is emdb-kg installed?)"
        raise ConfigError(f"unknown world {name!r}; registered worlds: {known}")
    try:
        factory: Callable[..., Any] = found.load()
    except Exception as exc:  # a broken plug-in: say which one, in one line
        raise WorldError(
            f"world {name!r} ({found.value}) cannot be loaded: {one_line(exc)}"
        ) from exc
    settings = dict(options or {})
    _check_options(name, factory, settings)
    try:
        world: World = factory(argument or None, trials=trials, **settings)
    except EmdbError:  # the factory's own refusal, already in one line
        raise
    except Exception as exc:
        raise WorldError(f"world {spec!r} raised as it was made: {one_line(exc)}") from exc
    problems = check_world(world)
    if problems:
        raise ConfigError(f"world {spec!r} cannot serve the loop: {'; '.join(problems)}")
    return world


def _check_options(name: str, factory: Callable[..., Any], options: Mapping[str, str]) -> None:
    """Refuse options the factory does not take, naming the ones it does."""
    try:
        parameters = inspect.signature(factory).parameters
    except (TypeError, ValueError):
        return
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters.values()):
        return
    taken = [
        p.name
        for p in parameters.values()
        if p.kind is inspect.Parameter.KEYWORD_ONLY and p.name != "trials"
    ]
    for key in options:
        if key not in taken:
            offered = ", ".join(taken) or "none"
            raise ConfigError(f"world {name!r} takes no option {key!r}; its options: {offered}")
