"""Reading the project's documents (formations and plans in JSON, fleet files in YAML) with one-line errors."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable, Literal, TypeVar

import yaml

from clipswarm_gcs.errors import UserError

T = TypeVar("T")


def _decode(text: str, syntax: Literal["JSON", "YAML"]) -> Any:
    """Parsed text; a syntax error becomes `ValueError` with a one-line reason."""
    if syntax == "JSON":
        try:
            return json.loads(text)
        except json.JSONDecodeError as err:
            raise ValueError(f"{err.msg}, line {err.lineno}") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ValueError(str(err).replace("\n", " ")) from None


def load_document(path: str | Path, what: str, make_it: str, parse: Callable[[Any], T],
                  syntax: Literal["JSON", "YAML"] = "JSON") -> T:
    """Read `path` as JSON or YAML and `parse` it; a missing, broken or malformed file, or a folder,
    is a `UserError`.

    `what` names the document ("plan file"), `make_it` says how to get one
    ("run `clipswarm-gcs plan` first"). `parse` may raise `UserError` itself
    for messages more precise than "incomplete or malformed".
    """
    path = Path(path)
    try:
        data = _decode(path.read_text(), syntax)
    except FileNotFoundError:
        raise UserError(f"{what} {path} does not exist; {make_it}") from None
    except IsADirectoryError:
        raise UserError(f"{what} {path} is a folder; name the file itself ({make_it})") from None
    except ValueError as err:
        raise UserError(f"{what} {path} is not valid {syntax} ({err})") from None
    try:
        return parse(data)
    except (KeyError, TypeError, ValueError, AttributeError) as err:
        raise UserError(f"{what} {path} is incomplete or malformed: {err!r}") from None
