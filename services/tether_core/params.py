"""The base of every plug-in's parameters (a controller's, a plant's): ``tether.Params``."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class Params(BaseModel):
    """Base of a controller's or a plant's parameters: unknown keys are errors, values are
    read-only, and a value must already have its field's type (``gain: yes`` or ``"0.1"``
    for a float is an error, as in the scenario; an int is taken for a float)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)
