"""Study files: the YAML schema (pydantic v2) and the loader.

A study file is a YAML mapping whose ``kind`` selects the schema (a discriminated
union). Every model forbids unknown keys. :func:`load_study` reads a file, rejects
duplicate keys (PyYAML would silently keep the last one), validates it, and raises
:class:`StudyError` naming every error found, one line each: the YAML path
(``n_values[2]``), the value, what was expected, and the line number; an unknown key
also gets the closest allowed key at its level ("did you mean 'mass'?").

Kinds: the union of every kind registered in :mod:`ccl_opt.study.registry` (the design
studies of :mod:`ccl_opt.study.schema.kinds`; the paper's reproductions of
:mod:`ccl_opt.paper`), on an ``array`` written with units
(:mod:`ccl_opt.study.schema.arrayspec`, :mod:`ccl_opt.study.schema.units`).

Adding a kind: subclass :class:`~ccl_opt.study.schema.base.StudyBase` with
``kind: Literal["..."]`` and register its runner with
``@ccl_opt.study.registry.register(Model, plotter=...)``.

A sweep's points are expanded and validated here too (:func:`ccl_opt.study.schema.kinds.expand_sweep`),
so a value that makes no valid study is reported by ``ccl-opt validate`` with the line
of that value.
"""

from __future__ import annotations

import difflib
import math
import re
import typing
from pathlib import Path
from typing import Annotated, Any, Union

import yaml
from pydantic import (
    BaseModel,
    Field,
    TypeAdapter,
    ValidationError,
)

from ccl_opt.study.schema.base import NAME_PATTERN, Real, StudyBase, StudyError, path_str  # noqa: F401


from ccl_opt.study import registry
from ccl_opt.study.schema.kinds import SweepCaseError, expand_sweep, path_tokens  # noqa: F401


def study_models() -> dict[str, type[BaseModel]]:
    """kind -> study model of every registered kind (:mod:`ccl_opt.study.registry`)."""
    return registry.models()


_ADAPTERS: dict[tuple, TypeAdapter] = {}


def _adapter() -> TypeAdapter:
    """The discriminated union of every registered study model (``kind`` selects the member),
    built once per set of registered kinds."""
    ms = tuple(study_models().values())
    if ms not in _ADAPTERS:
        _ADAPTERS[ms] = TypeAdapter(Annotated[Union[ms], Field(discriminator="kind")])
    return _ADAPTERS[ms]


def study_json_schema() -> dict:
    """The JSON schema of a study file (``ccl-opt schema``)."""
    return _adapter().json_schema()


# -- YAML with line numbers and duplicate-key detection ------------------------------------
def _where(source: str, line: int | None) -> str:
    return f"{source}:{line}" if line else source


def _compose(text: str, source: str) -> tuple[Any, dict[tuple, int]]:
    """Parse YAML into Python data plus a map YAML path -> 1-based line.

    Raises StudyError on a YAML syntax error or a duplicate key.
    """
    loader = None
    try:
        loader = yaml.SafeLoader(text)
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
                            f"{_where(source, knode.start_mark.line + 1)}: {path_str(path) or 'top level'}: "
                            f"a key must be a plain value, got {key!r}",
                            path_str(path), knode.start_mark.line + 1,
                        ) from None
                    kpath = path + (key,)
                    if key in out:
                        first = lines.get(kpath)
                        raise StudyError(
                            f"{_where(source, knode.start_mark.line + 1)}: {path_str(kpath)}: duplicate key "
                            f"{key!r} (first given on line {first}); expected each key once",
                            path_str(kpath), knode.start_mark.line + 1,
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
        if loader is not None:
            loader.dispose()
    return data, lines


def clean_loc(loc: tuple, data: Any) -> tuple:
    """A pydantic error location as a YAML path: union tags ('<paper>', a kind name used
    as a tag) removed, walking the data so that a real key is never taken for a tag."""
    out: list = []
    cur = data
    for el in loc:
        if isinstance(el, str) and el.startswith("<"):
            continue
        if isinstance(el, str) and isinstance(cur, dict) and el not in cur and cur.get("kind") == el:
            continue
        out.append(el)
        if isinstance(cur, dict):
            cur = cur.get(el)
        elif isinstance(cur, list) and isinstance(el, int) and 0 <= el < len(cur):
            cur = cur[el]
        else:
            cur = None
    return tuple(out)


def _lookup(data: Any, loc: tuple) -> Any:
    cur = data
    for el in loc:
        if isinstance(cur, dict) and el in cur:
            cur = cur[el]
        elif isinstance(cur, list) and isinstance(el, int) and 0 <= el < len(cur):
            cur = cur[el]
        else:
            return None
    return cur


def _describe(err: dict, data: Any) -> tuple[tuple, str]:
    """(path, 'what was expected') of one pydantic error, the union tags removed from loc."""
    loc = clean_loc(tuple(err["loc"]), data)
    typ = err["type"]
    ctx = err.get("ctx") or {}
    if typ == "extra_forbidden":
        return loc, "unknown key"
    if typ == "missing":
        return loc, "required field is missing"
    if typ == "union_tag_invalid":
        return loc + ("kind",), f"expected one of {ctx.get('expected_tags', '')}"
    if typ == "union_tag_not_found":
        parent = _lookup(data, loc)
        if not isinstance(parent, dict):
            return loc, "expected a mapping with a 'kind'"
        return loc + ("kind",), "required field is missing; expected one of " + (
            ", ".join(repr(k) for k in study_models()) if not loc else "the kinds a sweep runs: 'ideal', 'simulate', "
            "'size', 'montecarlo'")
    if typ in ("array_form", "values_form"):
        return loc, "expected " + err["msg"]
    msg = err["msg"]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, "):]
        m = _SUBPATH.match(msg)
        if m and _lookup(data, loc + tuple(path_tokens(m["path"])[:1])) is not None:
            # a model-level check about one of its fields: "field = value: expected ..."
            sub = loc + tuple(path_tokens(m["path"]))
            err["_value_text"] = m["value"]
            return sub, m["rest"] if m["rest"].startswith("expected") else "expected: " + m["rest"]
    return loc, "expected: " + _lower_first(msg)


def _lower_first(msg: str) -> str:
    return msg if msg[:2].isupper() or not msg else msg[0].lower() + msg[1:]


#: "path = value: rest" or "path: rest" at the start of a model validator's message.
_SUBPATH = re.compile(r"^(?P<path>[A-Za-z_]\w*(?:\[\d+\])*(?:\.[A-Za-z_]\w*(?:\[\d+\])*)*)(?: = (?P<value>.+?))?: (?P<rest>.+)$")


def _members(tp: Any) -> list:
    """The members of a Union (its Annotated wrappers kept), or [tp]."""
    if typing.get_origin(tp) is typing.Annotated:
        inner = typing.get_args(tp)[0]
        return _members(inner) if typing.get_origin(inner) in (Union, getattr(__import__("types"), "UnionType", None)) \
            else [tp]
    if typing.get_origin(tp) in (Union, getattr(__import__("types"), "UnionType", None)):
        return [m for a in typing.get_args(tp) for m in _members(a)]
    return [tp]


def _bare(tp: Any) -> Any:
    while typing.get_origin(tp) is typing.Annotated:
        tp = typing.get_args(tp)[0]
    return tp


def _tag_of(member: Any) -> str | None:
    """The discriminator tag of a union member: its ``Tag(...)``, or its ``kind`` literal."""
    if typing.get_origin(member) is typing.Annotated:
        for m in member.__metadata__:
            if type(m).__name__ == "Tag":
                return m.tag
    b = _bare(member)
    if isinstance(b, type) and issubclass(b, BaseModel) and "kind" in b.model_fields:
        lit = typing.get_args(b.model_fields["kind"].annotation)
        return lit[0] if len(lit) == 1 else None
    return None


def _step(tp: Any, el: Any) -> Any:
    """The type one step (a key, an index or a union tag of a pydantic error location)
    inside ``tp``; None when there is no such step."""
    members = [m for m in _members(tp) if _bare(m) is not type(None)]
    if len(members) > 1:
        for m in members:
            if _tag_of(m) == el:
                return m
        for m in members:
            got = _step(m, el)
            if got is not None:
                return got
        return None
    tp = _bare(members[0]) if members else None
    origin = typing.get_origin(tp)
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        f = tp.model_fields.get(el) if isinstance(el, str) else None
        return None if f is None else f.annotation
    if origin in (list, tuple) and isinstance(el, int):
        args = [a for a in typing.get_args(tp) if a is not Ellipsis]
        return args[el] if origin is tuple and el < len(args) and len(args) > 1 else (args[0] if args else None)
    if origin is dict and isinstance(el, str):
        return typing.get_args(tp)[1]
    return None


def allowed_keys(loc: tuple) -> list[str] | None:
    """The keys a study allows in the mapping that holds the last item of the pydantic
    error location ``loc`` (raw: union tags included), or None where that is not known."""
    models = study_models()
    if len(loc) < 2 or loc[0] not in models:
        return None
    tp: Any = models[loc[0]]
    for el in loc[1:-1]:
        tp = _step(tp, el)
        if tp is None:
            return None
    ms = [_bare(m) for m in _members(tp)]
    ms = [m for m in ms if isinstance(m, type) and issubclass(m, BaseModel)]
    return list(ms[0].model_fields) if len(ms) == 1 else None


def _unknown_key_hint(err: dict) -> str:
    """'; did you mean 'X'?' (the closest allowed key), else '; expected one of: ...'."""
    raw = tuple(err["loc"])
    keys = allowed_keys(raw)
    if not keys or not isinstance(raw[-1], str):
        return ""
    close = difflib.get_close_matches(raw[-1], keys, n=1, cutoff=0.6)
    if close:
        return f"; did you mean {close[0]!r}?"
    return f"; expected one of: {', '.join(keys)}"


def _error_line(err: dict, data: Any, lines: dict[tuple, int], source: str) -> tuple[str, str, int | None]:
    loc, expect = _describe(err, data)
    path = path_str(loc)
    line = lines.get(loc)
    if line is None:  # e.g. a missing key: point at its parent mapping
        for k in range(len(loc) - 1, -1, -1):
            if loc[:k] in lines:
                line = lines[loc[:k]]
                break
    if err["type"] == "extra_forbidden":
        expect += _unknown_key_hint(err)
    value = err.get("input")
    if err["type"] == "union_tag_invalid" and isinstance(value, dict):
        value = value.get("kind")
    if "_value_text" in err:
        text = f"{path or 'top level'}" + (f" = {err['_value_text']}" if err["_value_text"] else "") + f": {expect}"
    elif err["type"] in ("missing", "union_tag_not_found") or isinstance(value, (dict, list)):
        text = f"{path or 'top level'}: {expect}"
    else:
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
        study = _adapter().validate_python(data)
    except ValidationError as exc:
        # an unknown key before the other errors of its line: it is usually the cause of a
        # 'missing' one beside it
        raise _all_errors([_error_line(e, data, lines, source) + (e["type"] != "extra_forbidden",)
                           for e in exc.errors()]) from None
    if study.kind == "sweep":
        sweep_cases(study, source, lines)
    return study


def _all_errors(msgs: list[tuple]) -> StudyError:
    """One StudyError holding every error (text, path, line, rank within its line), one
    line each, by line number (an error without a line last); the first names the
    error's path and line."""
    seen: set = set()
    uniq = []
    for m in msgs:
        if m[0] not in seen:
            seen.add(m[0])
            uniq.append(m)
    uniq.sort(key=lambda m: (m[2] is None, m[2] or 0, m[3] if len(m) > 3 else 0))
    first, path, line = uniq[0][:3]
    return StudyError("\n".join(m[0] for m in uniq), path, line, [m[0] for m in uniq])


def sweep_cases(study, source: str = "<study>", lines: dict[tuple, int] | None = None) -> list[dict]:
    """The expanded, validated points of a sweep study (see
    :func:`ccl_opt.kinds.expand_sweep`); a bad point raises StudyError naming the value."""
    lines = lines or {}
    try:
        return expand_sweep(study)
    except SweepCaseError as exc:
        loc = exc.loc
        path = path_str(loc)
        line = lines.get(loc)
        for k in range(len(loc) - 1, -1, -1):
            if line is not None:
                break
            line = lines.get(loc[:k])
        shown = f" = {_short(exc.value)}" if exc.value is not None and not isinstance(exc.value, (dict, list)) else ""
        raise StudyError(f"{_where(source, line)}: {path}{shown}: {exc}", path, line) from None


def _reject_nonfinite(data: Any, path: tuple, source: str, lines: dict[tuple, int]) -> None:
    """NaN and inf are never meaningful in a study (YAML spells them .nan, .inf)."""
    if isinstance(data, dict):
        for k, v in data.items():
            _reject_nonfinite(v, path + (k,), source, lines)
    elif isinstance(data, list):
        for i, v in enumerate(data):
            _reject_nonfinite(v, path + (i,), source, lines)
    elif isinstance(data, float) and not math.isfinite(data):
        p = path_str(path)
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
    """The study with every default filled in and ``out`` resolved, for study.resolved.yaml:
    every quantity written with its unit (it loads back as the same study)."""
    d = study.model_dump(mode="json")
    d["out"] = str(study.out_dir)
    first = [k for k in ("name", "kind", "description", "out") if k in d]
    return {**{k: d[k] for k in first}, **{k: v for k, v in d.items() if k not in first}}
