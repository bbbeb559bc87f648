"""Reading the project's JSON documents (formations, plans) with one-line errors for users."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable, TypeVar

from clipswarm_gcs.errors import UserError

T = TypeVar("T")


def load_document(path: str | Path, what: str, make_it: str, parse: Callable[[dict[str, Any]], T]) -> T:
    """Read JSON at `path` and `parse` it; a missing, broken or malformed file is a `UserError`.

    `what` names the document ("plan file"), `make_it` says how to get one
    ("run `clipswarm-gcs plan` first").
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise UserError(f"{what} {path} does not exist; {make_it}") from None
    except json.JSONDecodeError as err:
        raise UserError(f"{what} {path} is not valid JSON ({err.msg}, line {err.lineno})") from None
    try:
        return parse(data)
    except (KeyError, TypeError, ValueError, AttributeError) as err:
        raise UserError(f"{what} {path} is incomplete or malformed: {err!r}") from None
