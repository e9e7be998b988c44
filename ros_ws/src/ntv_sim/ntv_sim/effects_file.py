"""The ``--effects FILE`` format of CONTRACT.md: library effects, force plugins, road.

::

    effects: [{name: joint_friction, params: {...}}, ...]      # the effect library
    plugins: [{path: my_effect.py, function: name, params: {...}}]
    road_profile: {path: my_road.py, function: name, params: {...}}

A plugin is called as ``name(t, q, qd, params)`` with the absolute coordinates of the
roll-plane model (length 24: x, y, phi of m_b1..m_b8, Table III order, paper frame) and
returns the generalised forces to add (length 24: N, N, N m). A road profile is called as
``name(s, tire, params)`` with the distance along the course s (m) and the tire name
(W1, W2, W3) and returns the road height under that tire (m). Paths are relative to the
YAML file.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
import importlib.util
from pathlib import Path
from typing import Any

import numpy as np
import yaml

KNOWN_KEYS = ('effects', 'plugins', 'road_profile')


class EffectsFileError(ValueError):
    """The effects file is unreadable or names something that does not exist."""


@dataclass(frozen=True)
class EffectsSpec:
    effects: tuple[tuple[str, dict[str, Any]], ...] = ()
    plugins: tuple[Callable[[float, Any, Any], Any], ...] = ()
    road: Callable[[Any, str], Any] | None = None
    source: dict[str, Any] = field(default_factory=dict)


def _load_function(entry: Any, where: str, base: Path) -> tuple[Callable[..., Any], dict]:
    if not isinstance(entry, dict):
        raise EffectsFileError(f'{where}: expected a mapping with path and function')
    for key in ('path', 'function'):
        if key not in entry:
            raise EffectsFileError(f'{where}: missing key {key!r}')
    path = (base / str(entry['path'])).resolve()
    if not path.is_file():
        raise EffectsFileError(f'{where}.path: no such file {path}')
    spec = importlib.util.spec_from_file_location(f'ntv_user_{path.stem}', path)
    if spec is None or spec.loader is None:
        raise EffectsFileError(f'{where}.path: cannot import {path}')
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except Exception as e:  # a user's module: any import-time error is bad input here
        raise EffectsFileError(f'{where}: importing {path.name} failed: '
                               f'{e.__class__.__name__}: {e}') from None
    fn = getattr(module, str(entry['function']), None)
    if not callable(fn):
        raise EffectsFileError(f'{where}.function: {path.name} has no function '
                               f'{entry["function"]!r}')
    params = entry.get('params', {}) or {}
    if not isinstance(params, dict):
        raise EffectsFileError(f'{where}.params: expected a mapping')
    return fn, params


def load(path: str | Path, library: tuple[str, ...] = ()) -> EffectsSpec:
    """Read an effects file; ``library`` is the tuple of effect names that exist."""
    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text()) or {}
    except OSError as e:
        raise EffectsFileError(f'cannot read effects file {p}: {e.strerror}') from None
    except yaml.YAMLError as e:
        raise EffectsFileError(f'effects file {p}: not valid YAML '
                               f'({e.__class__.__name__})') from None
    if not isinstance(data, dict):
        raise EffectsFileError(f'effects file {p}: expected a mapping at the top level')
    unknown = set(data) - set(KNOWN_KEYS)
    if unknown:
        raise EffectsFileError(f'effects file {p}: unknown key {sorted(unknown)[0]!r} '
                               f'(expected {", ".join(KNOWN_KEYS)})')
    effects = []
    for k, entry in enumerate(data.get('effects') or []):
        if not isinstance(entry, dict) or 'name' not in entry:
            raise EffectsFileError(f"effects[{k}]: missing key 'name'")
        if entry['name'] not in library:
            raise EffectsFileError(f'effects[{k}].name: unknown effect {entry["name"]!r} '
                                   f'(known: {", ".join(library) or "none"})')
        params = entry.get('params', {}) or {}
        if not isinstance(params, dict):
            raise EffectsFileError(f'effects[{k}].params: expected a mapping')
        effects.append((str(entry['name']), dict(params)))
    plugins = []
    for k, entry in enumerate(data.get('plugins') or []):
        fn, params = _load_function(entry, f'plugins[{k}]', p.parent)
        plugins.append(_plugin(fn, params, f'plugins[{k}] ({entry["function"]})'))
    road = None
    if data.get('road_profile') is not None:
        entry = data['road_profile']
        fn, params = _load_function(entry, 'road_profile', p.parent)
        road = _road(fn, params, f'road_profile ({entry["function"]})')
    return EffectsSpec(tuple(effects), tuple(plugins), road, data)


def _user_error(where: str, exc: Exception, at: str) -> EffectsFileError:
    """A user's function raised: one line that names it, where, and what it raised."""
    return EffectsFileError(f'{where} raised {exc.__class__.__name__} {at}: {exc}')


def _plugin(fn: Callable[..., Any], params: dict,
            where: str) -> Callable[[float, Any, Any], Any]:
    def plugin(t: float, q: Any, qd: Any) -> Any:
        try:
            return fn(t, q, qd, params)
        except Exception as exc:  # a user's function: whatever it raises is bad input
            raise _user_error(where, exc, f'at t = {t:.3f} s') from None
    return plugin


def _road(fn: Callable[..., Any], params: dict, where: str) -> Callable[[Any, str], Any]:
    def road(s: Any, tire: str) -> Any:
        s = np.asarray(s, float)
        try:
            try:
                out = np.asarray(fn(s, tire, params), float)
            except (TypeError, ValueError):   # e.g. math.sin on an array
                out = np.empty(0)
            if out.shape != s.shape:   # a scalar-only user function: call it per point
                out = np.array([float(fn(float(x), tire, params)) for x in s.ravel()])
        except Exception as exc:  # a user's function: whatever it raises is bad input
            raise _user_error(where, exc, f'for tire {tire}') from None
        return out.reshape(s.shape)
    return road
