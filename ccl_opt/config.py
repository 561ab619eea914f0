"""Study files: the YAML schema (pydantic v2) and the loader.

A study file is a YAML mapping whose ``kind`` selects the schema (a discriminated
union). Every model forbids unknown keys. :func:`load_study` reads a file, rejects
duplicate keys (PyYAML would silently keep the last one), validates it, and raises
:class:`StudyError` with a one-line message that names the YAML path
(``n_values[2]``), the value, what was expected, and the line number.

Kinds so far:

* ``paper_table3`` (:class:`PaperTable3Study`) — the paper's Table 3 and Figure 3
  reproduced by the ideal-synchronization analysis (Eqs. 30-49).

Adding a kind (issue 5: ``ideal``, ``simulate``, ``size``, ``sweep``, ``montecarlo``):
subclass :class:`StudyBase` with ``kind: Literal["..."]``, add it to :data:`Study`, and
register a runner in :mod:`ccl_opt.studies`. Quantities with units (pint) belong in
field types shared by the kinds; :class:`StudyBase` holds what every study has.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import yaml
from pydantic import BaseModel, ConfigDict, Field, StrictInt, TypeAdapter, ValidationError, field_validator

from .paper_data import TABLE3_N

#: Study names become folder names: letters, digits, ``_``, ``-``, ``.``.
NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.-]*$"


class StudyError(ValueError):
    """Bad study input. The message is one line naming the field, value and expectation.

    Attributes:
        path: the YAML path of the offending item (``"n_values[2]"``), or ``""`` for the
            file as a whole.
        line: 1-based line number in the file, or None.
        errors: every error found, as one-line strings (the message shows the first).
    """

    def __init__(self, message: str, path: str = "", line: int | None = None, errors: list[str] | None = None):
        super().__init__(message)
        self.path = path
        self.line = line
        self.errors = errors or [message]


class _Strict(BaseModel):
    """Base of every schema model: unknown keys are errors."""

    model_config = ConfigDict(extra="forbid")


class StudyBase(_Strict):
    """Fields every study has."""

    name: str = Field(
        pattern=NAME_PATTERN,
        max_length=100,
        description="Study name; also the default results folder results/<name>. "
        "Letters, digits, '_', '-', '.'.",
    )
    description: str = Field("", description="Free text, copied into the results.")
    out: str | None = Field(
        None,
        description="Results folder. Default results/<name>. A relative path is taken "
        "from the current working directory.",
    )

    @property
    def out_dir(self) -> Path:
        """The results folder: ``out`` or ``results/<name>``."""
        return Path(self.out) if self.out else Path("results") / self.name


#: n of Table 3 (2..6): the study compares against the paper row by row.
Table3N = Annotated[StrictInt, Field(ge=min(TABLE3_N), le=max(TABLE3_N))]


class PaperTable3Study(StudyBase):
    """The paper's Table 3 (maximum ideal synchronous torque per n and CCL, Eqs. 45-49)
    and Figure 3 (the torque curves), computed by the exact and cubic methods and set
    next to the published values."""

    kind: Literal["paper_table3"]
    n_values: list[Table3N] = Field(
        default_factory=lambda: list(TABLE3_N),
        min_length=1,
        description=f"Numbers of bodies n (yoke included) to compute; each in "
        f"{min(TABLE3_N)}..{max(TABLE3_N)}, the n of Table 3. Each n once.",
    )
    figure3_n: Table3N = Field(4, description="n of the Figure 3 curves (one subplot per CCL).")

    @field_validator("n_values")
    @classmethod
    def _unique(cls, v: list[int]) -> list[int]:
        seen = set()
        for x in v:
            if x in seen:
                raise ValueError(f"each n at most once; {x} is repeated")
            seen.add(x)
        return v


#: Every study kind; ``kind`` selects the member.
Study = Annotated[Union[PaperTable3Study], Field(discriminator="kind")]
_ADAPTER: TypeAdapter = TypeAdapter(Study)
STUDY_KINDS: tuple[str, ...] = ("paper_table3",)


def study_json_schema() -> dict:
    """The JSON schema of a study file (``ccl-opt schema``)."""
    return _ADAPTER.json_schema()


# -- YAML with line numbers and duplicate-key detection ------------------------------------
def _path_str(parts: tuple) -> str:
    s = ""
    for p in parts:
        if isinstance(p, int):
            s += f"[{p}]"
        else:
            s += ("." if s else "") + str(p)
    return s


def _where(source: str, line: int | None) -> str:
    return f"{source}:{line}" if line else source


def _compose(text: str, source: str) -> tuple[Any, dict[tuple, int]]:
    """Parse YAML into Python data plus a map YAML path -> 1-based line.

    Raises StudyError on a YAML syntax error or a duplicate key.
    """
    loader = yaml.SafeLoader(text)
    try:
        node = loader.get_single_node()
        lines: dict[tuple, int] = {}

        def walk(nd, path):
            lines.setdefault(path, nd.start_mark.line + 1)
            if isinstance(nd, yaml.MappingNode):
                loader.flatten_mapping(nd)  # merge keys (<<)
                out: dict = {}
                for knode, vnode in nd.value:
                    key = loader.construct_object(knode, deep=True)
                    try:
                        hash(key)
                    except TypeError:
                        raise StudyError(
                            f"{_where(source, knode.start_mark.line + 1)}: {_path_str(path) or 'top level'}: "
                            f"a key must be a plain value, got {key!r}",
                            _path_str(path), knode.start_mark.line + 1,
                        ) from None
                    kpath = path + (key,)
                    if key in out:
                        first = lines.get(kpath)
                        raise StudyError(
                            f"{_where(source, knode.start_mark.line + 1)}: {_path_str(kpath)}: duplicate key "
                            f"{key!r} (first given on line {first}); expected each key once",
                            _path_str(kpath), knode.start_mark.line + 1,
                        )
                    lines[kpath] = knode.start_mark.line + 1
                    out[key] = walk(vnode, kpath)
                return out
            if isinstance(nd, yaml.SequenceNode):
                return [walk(item, path + (i,)) for i, item in enumerate(nd.value)]
            return loader.construct_object(nd, deep=True)

        data = None if node is None else walk(node, ())
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise StudyError(f"{_where(source, line)}: not valid YAML: {problem}", "", line) from None
    finally:
        loader.dispose()
    return data, lines


def _describe(err: dict, data: Any) -> tuple[tuple, str]:
    """(path, 'what was expected') of one pydantic error, the kind tag removed from loc."""
    loc = tuple(err["loc"])
    if loc and isinstance(data, dict) and loc[0] == data.get("kind") and loc[0] in STUDY_KINDS:
        loc = loc[1:]
    typ = err["type"]
    if typ == "extra_forbidden":
        return loc, "unknown key"
    if typ == "missing":
        return loc, "required field is missing"
    if typ == "union_tag_invalid":
        return ("kind",), f"expected one of {', '.join(repr(k) for k in STUDY_KINDS)}"
    if typ == "union_tag_not_found":
        return ("kind",), f"required field is missing; expected one of {', '.join(repr(k) for k in STUDY_KINDS)}"
    msg = err["msg"]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, "):]
    return loc, "expected: " + msg[0].lower() + msg[1:]


def _known_keys(model: type[BaseModel]) -> str:
    return ", ".join(model.model_fields)


def _error_line(err: dict, data: Any, lines: dict[tuple, int], source: str) -> tuple[str, str, int | None]:
    loc, expect = _describe(err, data)
    path = _path_str(loc)
    line = lines.get(loc)
    if line is None:  # e.g. a missing key: point at its parent mapping
        for k in range(len(loc) - 1, -1, -1):
            if loc[:k] in lines:
                line = lines[loc[:k]]
                break
    if err["type"] == "extra_forbidden" and isinstance(data, dict) and data.get("kind") in STUDY_KINDS:
        model = {"paper_table3": PaperTable3Study}[data["kind"]]
        if len(loc) == 1:
            expect += f"; expected one of: {_known_keys(model)}"
    if err["type"] in ("missing", "union_tag_not_found"):
        text = f"{path or 'top level'}: {expect}"
    else:
        value = err.get("input")
        if err["type"] == "union_tag_invalid" and isinstance(value, dict):
            value = value.get("kind")
        text = f"{path or 'top level'} = {_short(value)}: {expect}"
    return f"{_where(source, line)}: {text}", path, line


def _short(value: Any) -> str:
    r = repr(value)
    return r if len(r) <= 60 else r[:57] + "..."


def validate_study(data: Any, source: str = "<study>", lines: dict[tuple, int] | None = None):
    """Validate already-parsed study data; raise StudyError naming the first bad field."""
    lines = lines or {}
    if not isinstance(data, dict):
        got = "an empty file" if data is None else f"a {type(data).__name__}"
        raise StudyError(
            f"{source}: expected a mapping with at least 'kind' and 'name', got {got}", "", lines.get(())
        )
    _reject_nonfinite(data, (), source, lines)
    try:
        return _ADAPTER.validate_python(data)
    except ValidationError as exc:
        msgs = [_error_line(e, data, lines, source) for e in exc.errors()]
        first, path, line = msgs[0]
        more = f" (and {len(msgs) - 1} more error{'s' if len(msgs) > 2 else ''})" if len(msgs) > 1 else ""
        raise StudyError(first + more, path, line, [m[0] for m in msgs]) from None


def _reject_nonfinite(data: Any, path: tuple, source: str, lines: dict[tuple, int]) -> None:
    """NaN and inf are never meaningful in a study (YAML spells them .nan, .inf)."""
    if isinstance(data, dict):
        for k, v in data.items():
            _reject_nonfinite(v, path + (k,), source, lines)
    elif isinstance(data, list):
        for i, v in enumerate(data):
            _reject_nonfinite(v, path + (i,), source, lines)
    elif isinstance(data, float) and not math.isfinite(data):
        p = _path_str(path)
        raise StudyError(f"{_where(source, lines.get(path))}: {p} = {data!r}: expected a finite number", p, lines.get(path))


def load_study(path: str | Path):
    """Read, check and validate a study file.

    Returns the study model (e.g. :class:`PaperTable3Study`). Raises :class:`StudyError`
    for a missing or unreadable file, invalid YAML, a duplicate key, or a value the
    schema rejects; the message starts with ``FILE:LINE:`` where the line is known.
    """
    p = Path(path)
    source = str(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise StudyError(f"{source}: study file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise StudyError(f"{source}: cannot read the study file ({exc.__class__.__name__}: {exc})") from None
    data, lines = _compose(text, source)
    return validate_study(data, source, lines)


def resolved_dict(study) -> dict:
    """The study with every default filled in and ``out`` resolved, for study.resolved.yaml."""
    d = study.model_dump(mode="json")
    d["out"] = str(study.out_dir)
    return d
