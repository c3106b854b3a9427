"""The sections of the scenario model, read off the pydantic models themselves.

Error messages name the keys a section takes ("did you mean 'fiedler_every'?",
"expected one of: ..."): they need the model behind each error location.
Reading them off the models, rather than listing them by hand, means a new
section cannot be forgotten (``metrics:`` once was).

A location pattern is pydantic's ``loc`` with list positions as ``int``, a mapping's
keys as ``str`` and a discriminated union's tag in place: ``("time",)``, ``("agents", int)``,
``("task", "formation")``, ``("faults", int, "delay")``.
"""

from __future__ import annotations

import types
from collections.abc import Iterator
from typing import Annotated, Any, Union, get_args, get_origin

from pydantic import BaseModel

Loc = tuple[object, ...]


def sections(model: type[BaseModel]) -> dict[Loc, type[BaseModel]]:
    """Every model inside ``model`` (itself at ``()``) by its location pattern."""
    return dict(_walk(model, ()))


def tags(model: type[BaseModel]) -> dict[str, tuple[str, ...]]:
    """The tags of each top-level field that is a discriminated union, in order."""
    out: dict[str, tuple[str, ...]] = {}
    for loc, _ in _walk(model, ()):
        tag = next((p for p in loc[1:] if isinstance(p, str)), None)
        if tag is not None and tag not in out.get(str(loc[0]), ()):
            out[str(loc[0])] = (*out.get(str(loc[0]), ()), tag)
    return out


def _walk(model: type[BaseModel], loc: Loc) -> Iterator[tuple[Loc, type[BaseModel]]]:
    yield loc, model
    for name, info in model.model_fields.items():
        for sub_loc, sub in _models(info.annotation, (*loc, name), info.discriminator is not None):
            yield from _walk(sub, sub_loc)


def _models(annotation: Any, loc: Loc, tagged: bool) -> Iterator[tuple[Loc, type[BaseModel]]]:
    """The models an annotation holds, each with its location pattern."""
    origin = get_origin(annotation)
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        yield ((*loc, _tag(annotation)) if tagged else loc), annotation
    elif origin is Annotated:
        inner, *meta = get_args(annotation)
        yield from _models(inner, loc, tagged or any(getattr(m, "discriminator", None)
                                                     for m in meta))
    elif origin is list:
        yield from _models(get_args(annotation)[0], (*loc, int), False)
    elif origin is dict:  # a mapping's values (plants.NAME): any key, marked str
        yield from _models(get_args(annotation)[1], (*loc, str), False)
    elif origin in (Union, types.UnionType):
        for member in get_args(annotation):
            yield from _models(member, loc, tagged)


def _tag(model: type[BaseModel]) -> str:
    """A union member's tag: the one value of its ``kind: Literal[...]``."""
    return str(get_args(model.model_fields["kind"].annotation)[0])
