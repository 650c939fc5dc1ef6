"""Checked tables of keys, shared by the scene (fluidsweep.scene) and the study file (fluidsweep.sweep).

A schema maps table -> key -> (type, default, check, doc). `type` is a type or a tuple of types
(`NUMBER`: an integer or a float, read as a float; true/false is never a number); `default` is the value of an
omitted key, or `REQUIRED`; `check(value)` returns None for a good value, else what is wrong with
it ("must be > 0"). Every message names the key as `table.key = value` and says how to fix it.
"""

from __future__ import annotations

import difflib
import math
from typing import Any

from fluidsweep.errors import SceneError

REQUIRED = object()
NUMBER = (int, float)


def type_name(t) -> str:
    if isinstance(t, tuple):
        return " or ".join(sorted({type_name(x) for x in t}))
    return {int: "an integer", float: "a number", str: "a string", bool: "true/false", dict: "a table"}.get(
        t, t.__name__
    )


def check_value(where: str, value, typ, check, error: type[SceneError] = SceneError):
    """`value` if it has type `typ` (true/false only where bool is), is finite and passes `check`;
    a `NUMBER` comes back as a float."""
    if isinstance(value, bool) and bool not in (typ if isinstance(typ, tuple) else (typ,)):
        raise error(f"{where} = {value!r}: expected {type_name(typ)}, not true/false")
    if not isinstance(value, typ):
        raise error(f"{where} = {value!r}: expected {type_name(typ)}")
    if isinstance(value, float) and not math.isfinite(value):
        raise error(f"{where} = {value!r}: must be a finite number")
    problem = check(value) if check is not None else None
    if problem:
        raise error(f"{where} = {value!r}: {problem}")
    return float(value) if typ is NUMBER else value


def unknown(kind: str, name: str, known, error: type[SceneError] = SceneError) -> SceneError:
    """The error for an unknown key, with the closest known one as a suggestion."""
    close = difflib.get_close_matches(name, list(known), n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return error(f"unknown {kind} {name!r}{hint}; known: {', '.join(sorted(known))}")


def check_top_level(data: dict, tables, keys, error: type[SceneError] = SceneError) -> None:
    """Every top-level entry of `data` is one of `tables` (and a table) or one of `keys`."""
    for key, value in data.items():
        if key in tables:
            if not isinstance(value, dict):
                raise error(f"[{key}] must be a table")
        elif key not in keys:
            raise unknown("top-level key or table", key, [*tables, *keys], error)


def check_table(
    table: str, given: dict, keys: dict[str, tuple], error: type[SceneError] = SceneError, hint: str = ""
) -> dict[str, Any]:
    """The keys of one table, checked, with defaults filled in, in the schema's order.

    An unknown key is refused first (`hint` is added to that message), then each value in order.
    """
    for key in given:
        if key not in keys:
            raise error(f"{unknown(f'key in [{table}]', key, keys)}{hint}")
    out = {}
    for key, (typ, default, check, _) in keys.items():
        where = f"{table}.{key}"
        if key in given:
            out[key] = check_value(where, given[key], typ, check, error)
        elif default is REQUIRED:
            raise error(f"{where} is required; add `{key} = ...` to the [{table}] table")
        else:
            out[key] = default
    return out


def positive(v):
    return None if v > 0 else "must be > 0"


def non_negative(v):
    return None if v >= 0 else "must be >= 0"


def open_unit(v):
    return None if 0 < v < 1 else "must lie in (0, 1)"


def at_least(low):
    def check(v):
        return None if v >= low else f"must be an integer >= {low}"

    return check


def choice(*options):
    def check(v):
        return None if v in options else f"must be one of {', '.join(map(repr, options))}"

    return check
