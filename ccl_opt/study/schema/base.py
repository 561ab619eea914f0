"""Building blocks shared by every study schema: the strict base model, the fields every
study has, the error type, and a few number types. See :mod:`ccl_opt.study.schema.loader` (the
loader and the union of kinds) and :mod:`ccl_opt.study.schema.kinds` (the design-study kinds)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Optional

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, StrictInt

#: Study names become folder names: letters, digits, ``_``, ``-``, ``.``.
NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.-]*$"


class StudyError(ValueError):
    """Bad study input. The message is one line per error found, each naming the field,
    value and expectation (and the line, in a file).

    Attributes:
        path: the YAML path of the first offending item (``"n_values[2]"``), or ``""``
            for the file as a whole.
        line: 1-based line number of that item in the file, or None.
        errors: every error found, as one-line strings (the lines of the message).
    """

    def __init__(self, message: str, path: str = "", line: int | None = None, errors: list[str] | None = None):
        super().__init__(message)
        self.path = path
        self.line = line
        self.errors = errors or [message]


class Strict(BaseModel):
    """Base of every schema model: unknown keys are errors."""

    model_config = ConfigDict(extra="forbid")


def not_bool(v: Any) -> Any:
    """Refuse a bool where a number is expected: YAML ``true``/``false`` would otherwise
    pass as 1.0/0.0 (a ``BeforeValidator`` of the number types)."""
    if isinstance(v, bool):
        raise ValueError(f"a number, not the boolean {v!r}")
    return v


#: A finite real number; a bool is refused. PyYAML reads ``1e5`` (no dot) as a string;
#: a numeric string is accepted so that ``1e5`` works as written.
Real = Annotated[float, BeforeValidator(not_bool), Field(allow_inf_nan=False)]
PositiveInt = Annotated[StrictInt, Field(ge=1)]


class StudyBase(Strict):
    """Fields every study has."""

    name: str = Field(
        pattern=NAME_PATTERN,
        max_length=100,
        description="Study name; also the default results folder results/<name>. "
        "Letters, digits, '_', '-', '.'.",
    )
    description: str = Field("", description="Free text, copied into the results.")
    out: Optional[str] = Field(
        None,
        description="Results folder. Default results/<name>. A relative path is taken "
        "from the current working directory.",
    )

    @property
    def out_dir(self) -> Path:
        """The results folder: ``out`` or ``results/<name>``."""
        return Path(self.out) if self.out else Path("results") / self.name


def path_str(parts: tuple) -> str:
    s = ""
    for p in parts:
        if isinstance(p, int):
            s += f"[{p}]"
        else:
            s += ("." if s else "") + str(p)
    return s
