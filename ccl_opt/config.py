"""Study files: the YAML schema (pydantic v2) and the loader.

A study file is a YAML mapping whose ``kind`` selects the schema (a discriminated
union). Every model forbids unknown keys. :func:`load_study` reads a file, rejects
duplicate keys (PyYAML would silently keep the last one), validates it, and raises
:class:`StudyError` with a one-line message that names the YAML path
(``n_values[2]``), the value, what was expected, and the line number.

Kinds:

* ``paper_table3`` (:class:`PaperTable3Study`) — the paper's Table 3 and Figure 3
  reproduced by the ideal-synchronization analysis (Eqs. 30-49).
* ``paper_table45`` (:class:`PaperTable45Study`) — the paper's Tables 4-5: the cable
  stiffness of Eq. 50 put into the flexible model (Eq. 21), plus a stiffness-convergence
  table of the flexible maximum torques against the ideal ones.
* ``ideal``, ``simulate``, ``size``, ``montecarlo``, ``sweep``, ``paper_sizing`` — the
  design studies of :mod:`ccl_opt.kinds`, on an ``array`` written with units
  (:mod:`ccl_opt.arrayspec`, :mod:`ccl_opt.units`).

Adding a kind: subclass :class:`StudyBase` with ``kind: Literal["..."]``, add it to
:data:`Study`, and register a runner in :mod:`ccl_opt.studies`.

A sweep's points are expanded and validated here too (:func:`ccl_opt.kinds.expand_sweep`),
so a value that makes no valid study is reported by ``ccl-opt validate`` with the line
of that value.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import yaml
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    StrictBool,
    StrictInt,
    TypeAdapter,
    ValidationError,
    ValidationInfo,
    field_validator,
)

from .paper_data import ASYNC_DEG_ROWS, TABLE3_N, TABLE4_N

from .schema_base import NAME_PATTERN, Real, StudyBase, StudyError, _not_bool, _path_str, _Strict  # noqa: F401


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


# -- paper_table45 --------------------------------------------------------------------------------
#: n of Table 4 (3..6): the columns of Tables 4-5.
Table4N = Annotated[StrictInt, Field(ge=min(TABLE4_N), le=max(TABLE4_N))]
#: n of the convergence table: any n of Table 3 (2..6), whose ideal maxima are known.
ConvergenceN = Annotated[StrictInt, Field(ge=min(TABLE3_N), le=max(TABLE3_N))]
#: Design asynchronous angle of Eq. 50, deg: > 0 and at most 10 (Eq. 29 is linear in it).
AsyncDeg = Annotated[Real, Field(gt=0.0, le=10.0)]
#: Cable stiffness, N/m. Bounded because the default step scales as k^-1/2: 1e10 N/m is
#: already 1.3e6 RK4 steps (about 6 s and 1 GB of history) for n = 6.
StiffnessNPerM = Annotated[Real, Field(ge=1e3, le=1e10)]

#: Tables 4-5 asynchronous angles (deg), erratum applied, without the 0.0 (ideal) row.
TABLE45_ASYNC_DEG: tuple[float, ...] = tuple(c for _, c in ASYNC_DEG_ROWS if c > 0)
#: Default convergence stiffnesses: 1e4..1e10 N/m, one per half decade (13 values).
DEFAULT_K_VALUES_N_PER_M: tuple[float, ...] = tuple(float(f"{10 ** (4 + 0.5 * j):.6g}") for j in range(13))


def _unique_list(v: list, what: str) -> list:
    seen = set()
    for x in v:
        if x in seen:
            raise ValueError(f"each {what} at most once; {x!r} is repeated")
        seen.add(x)
    return v


class HistoryCase(_Strict):
    """The case whose time histories are plotted (history_*.png/csv)."""

    n: Table4N = Field(4, description="Number of bodies n (3..6).")
    async_deg: AsyncDeg = Field(2.5, description="Design asynchronous angle of Eq. 50, deg (0 < x <= 10).")


class PaperTable45Study(StudyBase):
    """The paper's Tables 4-5 and a stiffness-convergence study of the flexible model.

    For each n and design asynchronous angle dtheta (deg), one cable stiffness for all
    CCLs from Eq. 50 sized on CCL-1, k = |tau_11,max|/(2 R1 R2 dtheta), with tau_11,max
    the ideal maximum of ``sizing_method``; the flexible model (Eq. 21 with Eqs. 28-29)
    is deployed to latch with it and its max |tau_11| and max |async| are set next to
    the ideal maximum and the paper's Tables 4-5. The convergence table runs the
    flexible model over ``k_values_N_per_m`` with and without cable damping of the ratio
    ``cable_damping_ratio``. Nothing is tuned toward the paper.
    """

    kind: Literal["paper_table45"]
    n_values: list[Table4N] = Field(
        default_factory=lambda: list(TABLE4_N),
        min_length=1,
        description="Numbers of bodies n (yoke included) of the Tables 4-5 comparison; each in 3..6 "
        "(Table 4's columns), each once.",
    )
    async_deg: list[AsyncDeg] = Field(
        default_factory=lambda: list(TABLE45_ASYNC_DEG),
        min_length=1,
        description="Design asynchronous angles of Eq. 50, deg (0 < x <= 10), each once. Angles not in "
        "Tables 4-5 (0.5, 1.0, ..., 3.0) get empty paper columns.",
    )
    sizing_method: Literal["exact", "cubic"] = Field(
        "exact",
        description="Ideal maximum that sizes k by Eq. 50: 'exact' (Newton on d tau/d theta_1) or "
        "'cubic' (the paper's Eqs. 46-49). The k of the other method is reported beside it.",
    )
    pretension_N: Annotated[Real, Field(gt=0.0)] | None = Field(
        None,
        description="Cable pretension T0 of every CCL, N (> 0). Default (null): each CCL's T0 equals its "
        "ideal max |dF_i| (the paper's lower bound). It only sets the slack flags: the linear cable law "
        "is kept and every |dF_i| > T0_i is flagged, never hidden.",
    )
    cable_damping_ratio: Annotated[Real, Field(gt=0.0, le=0.5)] = Field(
        0.02,
        description="Damping ratio zeta (0 < zeta <= 0.5) of the damped runs. Each CCL i gets the viscous "
        "cable damping c_i = zeta*sqrt(2 k m_eff,i) N*s/m, with 2k the stiffness of the CCL's stretch "
        "s_i = R_a theta_i + R_b theta_(i+1) (m) and m_eff,i = 1/(g_i^T M(0)^-1 g_i) kg its effective "
        "mass at the deployed configuration, g_i = (R_a at hinge i, R_b at hinge i+1).",
    )
    table45_damped: StrictBool = Field(
        True,
        description="Also run every Tables 4-5 case with the cable damping (columns damped_*). The "
        "paper's model, and the main columns, are undamped.",
    )
    convergence_n_values: list[ConvergenceN] = Field(
        default_factory=lambda: list(TABLE4_N),
        description="Numbers of bodies n of the convergence table (2..6), each once; [] skips it.",
    )
    k_values_N_per_m: list[StiffnessNPerM] = Field(
        default_factory=lambda: list(DEFAULT_K_VALUES_N_PER_M),
        min_length=2,
        description="Cable stiffnesses of the convergence table, N/m, strictly increasing, each in "
        "1e3..1e10 (the default step, and so the run time, grows as k^1/2).",
    )
    rate_fit_min_k_N_per_m: Annotated[Real, Field(gt=0.0)] = Field(
        1e8,
        validate_default=True,
        description="The convergence rate is the slope of log10|relative error| against log10 k "
        "fitted over the k_values_N_per_m >= this, N/m (at least 2 of them).",
    )
    late_window_theta1_deg: Annotated[Real, Field(gt=0.0, lt=45.0)] = Field(
        20.0,
        description="The 'late' window theta_1 <= this (deg, 0 < x < 45), where the ideal torque peak "
        "lies; the late_* columns are restricted to it, the early_* ones to theta_1 > 45 deg (the release "
        "transient), the mid_* ones to the swing in between.",
    )
    history: HistoryCase = Field(default_factory=HistoryCase, description="The case of the history plots.")
    scheme: Literal["rk4", "rk6", "gl4"] = Field("rk4", description="Integration scheme of ccl_opt.simulate.")
    dt_s: Annotated[Real, Field(gt=0.0, le=0.01)] | None = Field(
        None,
        description="Fixed step, s (0 < dt <= 0.01). Default (null): simulate's default step, 1/60 of the "
        "period of the fastest linearized mode (capped at 2 ms), so it shrinks as k^-1/2.",
    )

    @field_validator("n_values", "convergence_n_values")
    @classmethod
    def _unique_n(cls, v: list[int]) -> list[int]:
        return _unique_list(v, "n")

    @field_validator("async_deg")
    @classmethod
    def _unique_async(cls, v: list[float]) -> list[float]:
        return _unique_list(v, "angle")

    @field_validator("k_values_N_per_m")
    @classmethod
    def _increasing(cls, v: list[float]) -> list[float]:
        for a, b in zip(v, v[1:]):
            if not b > a:
                raise ValueError(f"strictly increasing stiffnesses; {b!r} follows {a!r}")
        return v

    @field_validator("rate_fit_min_k_N_per_m")
    @classmethod
    def _fit_range(cls, v: float, info: ValidationInfo) -> float:
        ks = info.data.get("k_values_N_per_m")
        if ks is None or not info.data.get("convergence_n_values"):  # already invalid, or no table
            return v
        m = sum(1 for k in ks if k >= v)
        if m < 2:
            raise ValueError(
                f"a bound that leaves at least 2 of k_values_N_per_m to fit (k >= {v!r} leaves {m})"
            )
        return v


from .kinds import (  # noqa: E402  (the design-study kinds build on the bases above)
    DESIGN_STUDIES,
    IdealStudy,
    MonteCarloStudy,
    PaperSizingStudy,
    SimulateStudy,
    SizeStudy,
    SweepCaseError,
    SweepStudy,
    expand_sweep,
)

#: Every study kind; ``kind`` selects the member.
Study = Annotated[
    Union[PaperTable3Study, PaperTable45Study, IdealStudy, SimulateStudy, SizeStudy, MonteCarloStudy, SweepStudy,
          PaperSizingStudy],
    Field(discriminator="kind"),
]
_ADAPTER: TypeAdapter = TypeAdapter(Study)
_MODELS: dict[str, type[BaseModel]] = {
    m.model_fields["kind"].annotation.__args__[0]: m for m in (PaperTable3Study, PaperTable45Study, *DESIGN_STUDIES)
}
STUDY_KINDS: tuple[str, ...] = tuple(_MODELS)


def study_json_schema() -> dict:
    """The JSON schema of a study file (``ccl-opt schema``)."""
    return _ADAPTER.json_schema()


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
            ", ".join(repr(k) for k in STUDY_KINDS) if not loc else "the kinds a sweep runs: 'ideal', 'simulate', "
            "'size', 'montecarlo'")
    if typ in ("array_form", "values_form"):
        return loc, "expected " + err["msg"]
    msg = err["msg"]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, "):]
        m = _SUBPATH.match(msg)
        if m and _lookup(data, loc + _tokens(m["path"])[:1]) is not None:
            # a model-level check about one of its fields: "field = value: expected ..."
            sub = loc + _tokens(m["path"])
            err["_value_text"] = m["value"]
            return sub, m["rest"] if m["rest"].startswith("expected") else "expected: " + m["rest"]
    return loc, "expected: " + _lower_first(msg)


def _lower_first(msg: str) -> str:
    return msg if msg[:2].isupper() or not msg else msg[0].lower() + msg[1:]


#: "path = value: rest" or "path: rest" at the start of a model validator's message.
_SUBPATH = re.compile(r"^(?P<path>[A-Za-z_]\w*(?:\[\d+\])*(?:\.[A-Za-z_]\w*(?:\[\d+\])*)*)(?: = (?P<value>.+?))?: (?P<rest>.+)$")


def _tokens(path: str) -> tuple:
    out: list = []
    for part in path.split("."):
        name, *idx = part.replace("]", "").split("[")
        out.append(name)
        out.extend(int(i) for i in idx)
    return tuple(out)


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
    if err["type"] == "extra_forbidden" and isinstance(data, dict) and data.get("kind") in _MODELS and len(loc) == 1:
        expect += f"; expected one of: {_known_keys(_MODELS[data['kind']])}"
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
        study = _ADAPTER.validate_python(data)
    except ValidationError as exc:
        # an unknown key first: it is usually the cause of a 'missing' one beside it
        errs = sorted(exc.errors(), key=lambda e: e["type"] != "extra_forbidden")
        msgs = [_error_line(e, data, lines, source) for e in errs]
        first, path, line = msgs[0]
        more = f" (and {len(msgs) - 1} more error{'s' if len(msgs) > 2 else ''})" if len(msgs) > 1 else ""
        raise StudyError(first + more, path, line, [m[0] for m in msgs]) from None
    if study.kind == "sweep":
        sweep_cases(study, source, lines)
    return study


def sweep_cases(study, source: str = "<study>", lines: dict[tuple, int] | None = None) -> list[dict]:
    """The expanded, validated points of a sweep study (see
    :func:`ccl_opt.kinds.expand_sweep`); a bad point raises StudyError naming the value."""
    lines = lines or {}
    try:
        return expand_sweep(study)
    except SweepCaseError as exc:
        loc = exc.loc
        path = _path_str(loc)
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
    """The study with every default filled in and ``out`` resolved, for study.resolved.yaml:
    every quantity written with its unit (it loads back as the same study)."""
    d = study.model_dump(mode="json")
    d["out"] = str(study.out_dir)
    first = [k for k in ("name", "kind", "description", "out") if k in d]
    return {**{k: d[k] for k in first}, **{k: v for k, v in d.items() if k not in first}}
