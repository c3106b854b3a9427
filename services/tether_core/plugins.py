"""One importer for the classes a scenario names by ``package.module:ClassName``
(controllers, plants), with the sentences that say why one does not load."""

from __future__ import annotations

import importlib
from typing import TypeVar

T = TypeVar("T")


def import_class(use: str, target: str, base: type[T], advice: str) -> type[T]:
    """The subclass of ``base`` at ``target`` ("module:Class", named ``use`` in the
    scenario); LookupError with a sentence saying why not. ``advice`` follows a missing
    module's message; ``{top}`` in it is the missing top-level package."""
    module_name, _, attr = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        top = (exc.name or module_name).split(".")[0]
        raise LookupError(f"cannot import {module_name!r} for {use!r}: no module named "
                          f"{exc.name!r}. " + advice.format(top=top)) from None
    except Exception as exc:  # users' modules may raise anything on import
        raise LookupError(f"cannot import {module_name!r} for {use!r}: "
                          f"{type(exc).__name__}: {exc}") from None
    cls = getattr(module, attr, None)
    if cls is None:
        raise LookupError(f"module {module_name!r} has no {attr!r}")
    if not (isinstance(cls, type) and issubclass(cls, base)):
        raise LookupError(f"{target} is not a subclass of tether.{base.__name__}")
    return cls
