"""What every request body has in common: unknown keys refused, no NaN or infinity in a number,
no text a database cannot store (a lone UTF-16 surrogate such as ``"\\ud800"``)."""

from __future__ import annotations

from typing import Any, get_args

from pydantic import BaseModel, ConfigDict, model_validator

#: the largest id a request may name: the largest integer a browser represents exactly
MAX_ID = 2**53 - 1


def _check_text(value: Any, depth: int = 0) -> None:
    if depth > 32:
        raise ValueError("the input is nested too deeply")
    if isinstance(value, str):
        try:
            value.encode("utf-8")
        except UnicodeEncodeError:
            raise ValueError("text must be valid Unicode (no lone surrogates)") from None
        if "\x00" in value:
            raise ValueError("text must not contain NUL characters")
    elif isinstance(value, dict):
        for k, v in value.items():
            _check_text(k, depth + 1)
            _check_text(v, depth + 1)
    elif isinstance(value, list | tuple):
        for v in value:
            _check_text(v, depth + 1)


class InputModel(BaseModel):
    """The base of every request body."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, str_strip_whitespace=True)

    @model_validator(mode="before")
    @classmethod
    def _storable_text(cls, data: Any) -> Any:
        _check_text(data)
        if isinstance(data, dict):  # JSON true/false is not a number (pydantic would take it)
            for name, field in cls.model_fields.items():
                value = data.get(name)
                allowed = {field.annotation, *get_args(field.annotation)}
                if isinstance(value, bool) and bool not in allowed:
                    raise ValueError(f"{name} must not be {str(value).lower()}")
        return data
