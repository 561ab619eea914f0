"""The study schema as Markdown tables, generated from the pydantic models
(``ccl-opt schema --markdown``): every field of every kind and of the blocks they
contain, with its unit, default and description. The README's field reference is this
output, so it cannot drift from the code."""

from __future__ import annotations

import typing
from typing import Any

from pydantic import BaseModel
from pydantic_core import PydanticUndefined

import re

from ccl_opt.study.schema.units import KINDS, FractionInfo, QuantityInfo, fmt

_SIGN = {"positive": "> 0", "nonnegative": ">= 0", "nonzero": "!= 0", "any": ""}


def _walk(tp: Any, found: dict) -> None:
    """Collect QuantityInfo/FractionInfo markers, Literal values, models and base types."""
    origin = typing.get_origin(tp)
    if origin is typing.Annotated:
        args = typing.get_args(tp)
        for m in tp.__metadata__:
            if isinstance(m, (QuantityInfo, FractionInfo)):
                found.setdefault("markers", []).append(m)
        _walk(args[0], found)
        return
    if origin is typing.Literal:
        found.setdefault("literals", []).extend(typing.get_args(tp))
        return
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        for a in typing.get_args(tp):
            _walk(a, found)
        return
    if origin in (list, tuple, dict):
        found.setdefault("containers", []).append(origin.__name__)
        for a in typing.get_args(tp):
            if a is not Ellipsis:
                _walk(a, found)
        return
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        found.setdefault("models", []).append(tp)
        return
    if tp is type(None):
        found["optional"] = True
        return
    found.setdefault("types", []).append(getattr(tp, "__name__", str(tp)))


def _type_text(found: dict) -> str:
    parts = []
    for m in found.get("markers", []):
        if isinstance(m, QuantityInfo):
            k = KINDS[m.kind]
            parts.append(f"{k.name} [{k.si.replace('**', '^')}] {_SIGN[m.sign]}".strip())
        else:
            parts.append(f"fraction 0..{m.upper:g} (plain number or `%`)")
    if found.get("literals"):
        parts.append(" / ".join(f"`{v}`" for v in found["literals"]))
    for mdl in found.get("models", []):
        parts.append(f"[{mdl.__name__}](#{mdl.__name__.lower()})")
    if "Any" in found.get("types", []) and found.get("containers"):
        parts.insert(0, "values")
    if not found.get("markers"):
        base = [t for t in found.get("types", []) if t not in ("Any",)]
        names = {"float": "number", "int": "integer", "str": "text", "bool": "true/false"}
        if base:
            parts.append(" / ".join(dict.fromkeys(names.get(t, t) for t in base)))
    cont = found.get("containers", [])
    text = "; ".join(dict.fromkeys(parts)) or "any"
    if cont:
        text = f"{cont[0]} of " + text
    if found.get("optional"):
        text += "; or null"
    return text


def _default(field, found: dict) -> str:
    if field.is_required():
        return "**required**"
    d = field.default
    q = [m for m in found.get("markers", []) if isinstance(m, QuantityInfo)]
    if q and isinstance(d, float):
        return f"`{fmt(d, q[0].kind)}`"
    if q and isinstance(d, tuple):
        return "`[" + ", ".join(fmt(v, q[0].kind) for v in d) + "]`"
    if isinstance(d, tuple):
        return f"`{list(d)!r}`"
    if d is PydanticUndefined and field.default_factory is not None:
        try:
            d = field.default_factory()
        except TypeError:
            return "(see description)"
    if isinstance(d, BaseModel):
        return "(defaults of the block)"
    return f"`{d!r}`" if d is not None else "null"


#: Fields documented once, in the "every study" table.
COMMON = ("name", "description", "out", "execution")
#: A sweep's inner study is one of these case models: the kind's fields without COMMON.
CASE_OF = {"IdealCase": "ideal", "SimulateCase": "simulate", "SizeCase": "size", "MonteCarloCase": "montecarlo"}


def model_table(model: type[BaseModel], seen: set, out: list[str], title: str | None = None,
                skip: tuple = ()) -> None:
    if model in seen or model.__name__ in CASE_OF:
        return
    seen.add(model)
    doc = ""
    for cls in model.__mro__:
        d = (cls.__doc__ or "").strip()
        if d and not d.startswith("A study of kind") and cls.__name__ not in ("StudyBase", "Strict", "BaseModel"):
            doc = d
            break
    doc = re.sub(r"\s+", " ", doc.split("\n\n")[0])
    out.append(f"### {title or model.__name__}\n")
    out.append(f"<a id=\"{model.__name__.lower()}\"></a>{doc}\n")
    out.append("| field | type and unit | default | description |")
    out.append("|---|---|---|---|")
    nested = []
    first = [k for k in ("name", "kind", "description", "out") if k in model.model_fields and k not in skip]
    order = first + [k for k in model.model_fields if k not in first and k not in skip]
    for name in order:
        f = model.model_fields[name]
        found: dict = {}
        _walk(f.annotation, found)
        for md in f.metadata:
            if isinstance(md, (QuantityInfo, FractionInfo)):
                found.setdefault("markers", []).append(md)
        desc = (f.description or "").replace("|", "\\|")
        if any(m.__name__ in CASE_OF for m in found.get("models", [])):
            found["models"] = []
            found["types"] = ["mapping"]
            desc += (" The inner study: the fields of kind ideal, simulate, size or montecarlo (below), without "
                     "name, description, out and execution.")
        if name == "kind" and not desc:
            desc = "Selects the kind of study."
        out.append(f"| `{name}` | {_type_text(found).replace('|', '/')} | {_default(f, found)} | {desc} |")
        nested += found.get("models", [])
    out.append("")
    for m in nested:
        model_table(m, seen, out)


def schema_markdown() -> str:
    """Markdown reference of every study kind and block."""
    from ccl_opt.study.schema.loader import study_models

    out = ["## Study file reference (generated by `ccl-opt schema --markdown`)\n",
           "Units: a field with a physical dimension takes a string with its unit (`11.95 kg`, `100 mm`, `90 deg`, "
           "`2.7 N*mm/deg`), converted by pint to SI; a plain number is refused there, because its unit would be a "
           "guess. Plain numbers are taken only where the unit is not in doubt: dimensionless fields (fractions, "
           "ratios, scale factors, counts, seeds) and fields whose key names the unit (`pretension_N`, `async_deg`, "
           "`k_values_N_per_m` of the paper_* kinds). Fractions also take percent (`3 %`). Angles must carry `deg` or "
           "`rad`. Unknown keys are errors. Types below give the SI unit in brackets; any unit pint converts to it "
           "is accepted (`mm`, `g`, `N*mm/deg`, `lbf` ...).\n"]
    from ccl_opt.study.schema.kinds import Execution, SweepStudy

    seen: set = set()
    out.append("### Every study\n")
    out.append("| field | type and unit | default | description |")
    out.append("|---|---|---|---|")
    for name in COMMON:
        f = SweepStudy.model_fields[name]
        found: dict = {}
        _walk(f.annotation, found)
        extra = " (kinds montecarlo, sweep, paper_sizing)" if name == "execution" else ""
        out.append(f"| `{name}` | {_type_text(found)} | {_default(f, found)} | {(f.description or '')}{extra} |")
    out.append("")
    model_table(Execution, seen, out)
    for kind, model in study_models().items():
        model_table(model, seen, out, f"kind: `{kind}`", skip=COMMON)
    return "\n".join(out)
