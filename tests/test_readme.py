"""README.md cannot drift from what it quotes: every number in it is either a claim tied
to its source, or listed as text that claims nothing.

* :data:`CLAIMS` (one table): each entry is a phrase of the README with ``{name:format}``
  placeholders and, per placeholder, its source: a cell or column of a committed results
  CSV/JSON/YAML under ``results/`` or ``studies/``, a constant of the code, or the bound a
  test asserts (or the tolerance every call of a check passes), parsed from the test's own
  code. The phrase, filled with the sources' values at the printed rounding, must occur in
  the README. Tables are one entry each (header, separator and one line per source row),
  so a row added, dropped or changed fails as well.
* :data:`NON_CLAIMS`: literal phrases whose numbers claim nothing (equation and table
  numbers, example inputs, list numbering, hand-measured durations), each group with
  its reason. Every phrase must occur in the README.
* Every number in the README (digits not glued to a word: ``RK4``, ``ccl2`` and ``n4``
  are names) must lie inside an occurrence of a claim or of a non-claim phrase.

So a changed number either breaks its claim (the filled phrase is gone) or is left
uncovered; ``test_planted_changes_are_caught`` checks that on planted edits.

Placeholder formats are Python's, plus ``%`` before a spec (the value is a fraction,
printed in per cent: ``{p:%.2f}`` gives ``13.68`` for 0.1368) and ``sci``/``sci1``
(compact scientific: ``1e-4``, ``2.3e-8``). When the README's numbers change (a study
or benchmark is rerun), nothing here changes; when it quotes something new, add a row.
"""

from __future__ import annotations

import ast
import inspect
import json
import math
import re
import string
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable

import pandas as pd
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


# --------------------------------------------------------------------------- sources
# A source is a zero-argument callable giving the value; ``str(source)`` says where it
# comes from (shown when a claim fails).

@dataclass(frozen=True)
class Source:
    where: str
    get: Callable[[], Any]

    def __call__(self):
        return self.get()

    def __str__(self):
        return self.where


#: file texts that replace the committed ones (the self-tests plant changes through it)
_READ_OVERRIDES: dict[str, str] = {}


def _read(path: str) -> Any:
    if path in _READ_OVERRIDES:
        return _READ_OVERRIDES[path]
    return _load(path)


@lru_cache(maxsize=None)
def _load(path: str) -> Any:
    p = ROOT / path
    if p.suffix == ".csv":
        return pd.read_csv(p)
    if p.suffix == ".json":
        return json.loads(p.read_text(encoding="utf-8"))
    if p.suffix in (".yaml", ".yml"):
        return yaml.safe_load(p.read_text(encoding="utf-8"))
    return p.read_text(encoding="utf-8")


def _walk(obj: Any, path: str) -> Any:
    """``a.b[0].c`` (index), ``cases[n=6]`` (the list element whose field n is 6), ``cases.4``
    (dict key '4')."""
    for part in re.findall(r"[^.\[\]]+|\[[^\]]*\]", path):
        if part.startswith("["):
            sel = part[1:-1]
            if "=" in sel:
                k, v = sel.split("=", 1)
                hits = [e for e in obj if str(e.get(k)) == v]
                assert len(hits) == 1, f"{path}: {len(hits)} elements with {k} = {v}"
                obj = hits[0]
            else:
                obj = obj[int(sel)]
        else:
            obj = obj[part]
    return obj


def js(path: str, key: str, then: Callable[[Any], Any] | None = None) -> Source:
    """A field of a committed JSON or YAML file (``key`` as in :func:`_walk`)."""
    return Source(f"{path}: {key}", lambda: (then or (lambda v: v))(_walk(_read(path), key)))


def cell(path: str, column: str, **where) -> Source:
    """One cell of a committed CSV: the row where every ``column = value`` of ``where``."""
    def get():
        df = _read(path)
        for k, v in where.items():
            df = df[df[k] == v]
        assert len(df) == 1, f"{path}: {len(df)} rows with {where}"
        return df[column].iloc[0]
    return Source(f"{path}: {column} where {where}", get)


def column(path: str, reduce: Callable[[pd.DataFrame], Any], what: str) -> Source:
    """A function of a committed CSV (``what`` says which)."""
    return Source(f"{path}: {what}", lambda: reduce(_read(path)))


def const(path: str, name: str) -> Source:
    """A module-level constant of a Python file, read from its syntax tree (not imported)."""
    def get():
        for node in ast.parse(_read(path)).body:
            if isinstance(node, ast.Assign):
                for t in node.targets:
                    names = [t] if isinstance(t, ast.Name) else list(getattr(t, "elts", []))
                    vals = [node.value] if isinstance(t, ast.Name) else list(getattr(node.value, "elts", []))
                    for tn, tv in zip(names, vals):
                        if isinstance(tn, ast.Name) and tn.id == name:
                            return ast.literal_eval(tv)
        raise AssertionError(f"{path}: no constant {name}")
    return Source(f"{path}: {name}", get)


def code(what: str, get: Callable[[], Any]) -> Source:
    """A value of the library itself (a default argument, a data constant)."""
    return Source(what, get)


def given(value: Any, reason: str) -> Source:
    """A value the README states by decision, with no file to tie it to (say why)."""
    return Source(f"given: {reason}", lambda: value)


def derived(what: str, fn: Callable[..., Any], *sources: Source) -> Source:
    return Source(f"{what} of ({'; '.join(map(str, sources))})", lambda: fn(*(s() for s in sources)))


def asserted(test_file: str, functions: tuple[str, ...], each: tuple[str, ...] = ()) -> Source:
    """The bound that the named test functions assert: the number right of ``<`` / ``<=``
    in their ``assert`` statements whose text matches one of ``each`` (regexes). Every
    function must have an assert matching each pattern, and all those bounds must be one
    value: then the README may quote it as the tolerance of that check."""
    def get():
        src = _read(f"tests/{test_file}")
        tree = ast.parse(src)
        funcs = {n.name: n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
        bounds = set()
        for fname in functions:
            assert fname in funcs, f"tests/{test_file}: no function {fname}"
            found = {pat: False for pat in each} if each else {"": False}
            for node in ast.walk(funcs[fname]):
                if not isinstance(node, ast.Assert):
                    continue
                text = ast.get_source_segment(src, node) or ""
                hit = [pat for pat in found if re.search(pat, text)]
                if not hit:
                    continue
                these = [c.comparators[i] for c in ast.walk(node.test) if isinstance(c, ast.Compare)
                         for i, op in enumerate(c.ops) if isinstance(op, (ast.Lt, ast.LtE))]
                these = [ast.literal_eval(t) for t in these if isinstance(t, ast.Constant)]
                if these:
                    bounds.update(these)
                    for pat in hit:
                        found[pat] = True
            missing = [pat for pat, ok in found.items() if not ok]
            assert not missing, f"tests/{test_file}::{fname} asserts no bound on {missing}"
        assert len(bounds) == 1, f"tests/{test_file} {functions}: bounds {sorted(bounds)}, expected one"
        return bounds.pop()
    return Source(f"tests/{test_file}: the bound asserted in {', '.join(functions)}", get)


# --------------------------------------------------------------------------- formats

class _Fmt(string.Formatter):
    def format_field(self, value, spec):
        if spec.startswith("%"):
            return format(100.0 * float(value), spec[1:])
        if spec.startswith("sci"):
            digits = int(spec[3:] or 0)
            mant, exp = format(float(value), f".{digits}e").split("e")
            return f"{mant}e{int(exp)}"
        return super().format_field(value, spec)


FMT = _Fmt()


# --------------------------------------------------------------------------- claims

@dataclass
class Claim:
    """A README phrase with ``{name:format}`` placeholders and the source of each.

    ``rows`` (optional) makes the claim a repeat: the phrase ``row`` is filled once per
    row of the DataFrame the source gives (its columns are the placeholders) and the
    results are joined by ``sep`` between ``text`` (first) and ``end``."""

    text: str
    sources: dict[str, Source] = field(default_factory=dict)
    rows: Source | None = None
    row: str = ""
    sep: str = " "
    end: str = ""

    def expected(self) -> str:
        vals = {k: s() for k, s in self.sources.items()}
        head = FMT.format(self.text, **vals)
        if self.rows is None:
            return head
        body = self.sep.join(FMT.format(self.row, **vals, **r) for r in self.rows().to_dict("records"))
        return head + body + self.end

    def lines(self) -> list[str]:
        """The repeated parts one by one (a table's rows), to name the one that differs."""
        vals = {k: s() for k, s in self.sources.items()}
        return [FMT.format(self.text, **vals)] + [FMT.format(self.row, **vals, **r)
                                                  for r in self.rows().to_dict("records")]

    def where(self) -> str:
        parts = [f"{k} <- {s}" for k, s in self.sources.items()]
        if self.rows is not None:
            parts.append(f"rows <- {self.rows}")
        return "; ".join(parts)


def table(header: str, rows: Source, row: str, **sources: Source) -> Claim:
    """A Markdown table: its header line, the separator and one line per source row."""
    sep = "|" + "---|" * (header.count("|") - 1)
    return Claim(header + " " + sep + " ", sources, rows=rows, row=row, sep=" ")


RS = "results/robust_sizing/summary.csv"
RS4 = "results/robust_sizing_n4/summary.csv"
TP = "results/tolerance_prices_n4/"
PT = "results/price_of_failure_target_n4/"
WC = "results/worst_case_n4/"
LW = "results/size_locked_wing/"
RL = "results/robust_locked_wing/"
PS = "results/paper_sizing/summary.csv"
T3 = "results/paper_table3/table3.csv"
T45 = "results/paper_table45/table45.csv"
B = "results/benchmarks/"
ROBUST_LABEL = {"paper": "paper rule", "nlp": "nominal NLP", "nlp_robust": "robust NLP"}


def _robust_rows(df: pd.DataFrame) -> pd.DataFrame:
    df = df[df.p_any.notna()].copy()
    df["order"] = df.method.map({"paper": 0, "nlp": 1, "nlp_robust": 2})
    df = df.sort_values(["n", "order"])
    df["design"] = [ROBUST_LABEL[m] + ("" if m != "nlp_robust" else " (accepted)" if a == True  # noqa: E712
                                       else " (**not accepted**)") for m, a in zip(df.method, df.accepted)]
    return df


def _paper_sizing_rows(df: pd.DataFrame) -> pd.DataFrame:
    w = df.pivot(index="n", columns="method", values="sum_T0_N").reset_index()
    ver = df[df.method == "paper"].set_index("n").verified
    w["paper_verified"] = ["yes" if bool(ver[n]) else "no: a strand goes slack" for n in w.n]
    return w


def _robust_shares(df: pd.DataFrame) -> pd.DataFrame:
    s = df.set_index(["n", "method"]).sum_T0_N
    ns = sorted({n for n, m in s.index if m == "nlp_robust"})
    return pd.DataFrame({"n": ns, "share": [s[(n, "nlp_robust")] / s[(n, "paper")] for n in ns]})


def _le_25(df: pd.DataFrame) -> pd.DataFrame:
    sel = df[df.async_design_deg <= 2.5 + 1e-12]
    assert (sel.rel_error_pct < 0).all(), "the README says 'below' the ideal maximum"
    return sel


def _and(items) -> str:
    items = [str(i) for i in items]
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def _met(ok: bool) -> str:
    return "met" if ok else "not met"


def _tol(path: str, key: str) -> Source:
    return js(path, f"tolerances.{key}")


def _bench_cpus() -> set:
    """environment.cpu_count of every results/benchmarks/<name>.json that its benchmark
    benchmarks/bench_<name>.py wrote. Any other JSON there must be a reference-value file
    naming the script that made it (``script``, not a bench_ script): it has no one machine."""
    cpus = set()
    for p in sorted((ROOT / B).glob("*.json")):
        doc = _read(f"{B}{p.name}")
        if (ROOT / "benchmarks" / f"bench_{p.stem}.py").is_file():
            cpus.add(_walk(doc, "environment.cpu_count"))
        else:
            script = doc.get("script", "") if isinstance(doc, dict) else ""
            assert (ROOT / script).is_file() and not Path(script).name.startswith("bench_"), (
                f"{B}{p.name}: neither a benchmark's output (no benchmarks/bench_{p.stem}.py) nor a "
                "reference-value file naming its script")
    assert cpus, f"no benchmark JSON in {B}"
    return cpus


def passed(test_file: str, function: str, arg: int, defined_in: str | None = None) -> Source:
    """The tolerance that every call of ``function`` in ``tests/<test_file>`` passes as its
    positional argument ``arg`` (a literal, or a module constant of that file), where
    ``function`` (in ``tests/<defined_in>``, else in the same file) asserts ``... < <that
    parameter>``. At least one call, and all of them one value: then the README may quote it
    as the tolerance of that check."""
    def get():
        src = _read(f"tests/{test_file}")
        tree = ast.parse(src)
        dsrc = _read(f"tests/{defined_in}") if defined_in else src
        defs = [n for n in ast.walk(ast.parse(dsrc)) if isinstance(n, ast.FunctionDef) and n.name == function]
        assert len(defs) == 1, f"tests/{defined_in or test_file}: {len(defs)} definitions of {function}"
        param = defs[0].args.args[arg].arg
        bounded = any(isinstance(op, (ast.Lt, ast.LtE)) and isinstance(c, ast.Name) and c.id == param
                      for a in ast.walk(defs[0]) if isinstance(a, ast.Assert)
                      for cmp in ast.walk(a.test) if isinstance(cmp, ast.Compare)
                      for op, c in zip(cmp.ops, cmp.comparators))
        assert bounded, f"{function} asserts no '< {param}'"
        values = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and getattr(node.func, "id", None) == function:
                assert len(node.args) > arg, f"tests/{test_file}: a call of {function} without its {param}"
                a = node.args[arg]
                values.add(const(f"tests/{test_file}", a.id)() if isinstance(a, ast.Name) else ast.literal_eval(a))
        assert len(values) == 1, f"tests/{test_file}: {function} called with {param} {sorted(values)}, expected one"
        return values.pop()
    return Source(f"tests/{test_file}: the {function!r} argument {arg} of every call", get)


def _one(*values):
    assert len(set(values)) == 1, f"tolerances {values}, expected one"
    return values[0]


def _simulate_default(name: str) -> Source:
    def get():
        from ccl_opt.simulation import simulate
        return inspect.signature(simulate).parameters[name].default
    return code(f"ccl_opt.simulation.simulate's default {name}", get)


def _paper_pulleys_mm() -> Source:
    def get():
        from ccl_opt.array import PAPER_PANEL_PULLEY_RADIUS_M, PAPER_ROOT_PULLEY_RADIUS_M
        return 2000 * PAPER_ROOT_PULLEY_RADIUS_M, 2000 * PAPER_PANEL_PULLEY_RADIUS_M
    return code("ccl_opt.array.PAPER_ROOT/PANEL_PULLEY_RADIUS_M, as diameters in mm", get)


def _scheme_orders() -> Source:
    def get():
        from ccl_opt.integrator import scheme_order
        return [scheme_order(s) for s in ("rk4", "rk6", "gl4")]
    return code("ccl_opt.integrator.scheme_order of rk4, rk6, gl4", get)


def _same_robust_design(d):
    """The n of robust_sizing's rows whose designs are the flagship's, bit for bit (sum T0
    of the nominal and robust NLP); None (a claim that fails) when they differ."""
    flag = pd.read_csv(ROOT / RS4)
    n = int(flag.n.iloc[0])
    for method in ("nlp", "nlp_robust"):
        a = d[(d.n == n) & (d.method == method)].sum_T0_N
        b = flag[flag.method == method].sum_T0_N
        if len(a) != 1 or len(b) != 1 or float(a.iloc[0]) != float(b.iloc[0]):
            return None
    return n


def _cp_level() -> Source:
    def get():
        from ccl_opt.sizing.tolerances import cp_upper
        return inspect.signature(cp_upper).parameters["level"].default
    return code("ccl_opt.sizing.tolerances.cp_upper's default level", get)


def _exit(name: str) -> Source:
    return const("ccl_opt/cli.py", name)


def _signal_exit(sig: str) -> Source:
    def get():
        import signal

        from ccl_opt.study.execution.interrupt import EXIT_CODES
        return EXIT_CODES[int(getattr(signal, sig))]
    return code(f"ccl_opt.study.execution.interrupt.EXIT_CODES[{sig}]", get)


def _cases_n(prefix: str) -> Source:
    """The n of the test_simulation cross-check cases named ``<prefix>-n<N>`` (CASES' keys)."""
    def get():
        tree = ast.parse(_read("tests/test_simulation.py"))
        for node in tree.body:
            if isinstance(node, ast.Assign) and any(getattr(t, "id", "") == "CASES" for t in node.targets):
                keys = [k.value for k in node.value.keys]
                return [int(k.rsplit("-n", 1)[1]) for k in keys if k.startswith(prefix + "-n")]
        raise AssertionError("tests/test_simulation.py: no CASES")
    return Source(f"tests/test_simulation.py: CASES named {prefix}-n<N>", get)


SIZ6 = "cases[n=6]"
STIFF = "stiff.rows"
DS = B + "default_simulate.json"
MCB = B + "montecarlo.json"
DERIV = "test_sizing_derivatives.py"
SENS = "test_sensitivity.py"


def _rows_within(diff: dict) -> float:
    """The largest difference between two revisions' study rows (the flags identical)."""
    assert diff["identical_flags"], "the rows' flags differ: 'rows within' claims they agree"
    return max(diff["largest_rel_diff"][1], diff["dt_s_rel_diff"], diff["n_steps_rel_diff"],
               diff["energy_rel_error_abs_diff"])


def _load_range(env: dict) -> list:
    """The 1-minute load averages at a benchmark's start and end, lower first."""
    return sorted([env["loadavg_start"][0], env["loadavg_end"][0]])


#: The README's claims: phrase -> sources (see the module docstring).
CLAIMS: list[Claim] = [
    # -- the first commands
    Claim("runs the flagship study: robust sizing of the paper's n = {n} array,",
          {"n": js("studies/robust_sizing_n4.yaml", "n_values", lambda v: _one(*v))}),
    # -- Main results: the flagship
    Claim("**The flagship: a robust n = {n} design** (`studies/robust_sizing_n4.yaml`, the first command): the "
          "paper's n = {n} array under the tolerances below, the same three designs on one independent Monte Carlo "
          "of {s:.0f} samples.",
          {"n": js("studies/robust_sizing_n4.yaml", "n_values", lambda v: _one(*v)),
           "s": column(RS4, lambda d: _one(*d.mc_samples.dropna()), "mc_samples (one value)")}),
    table("| design | sum T0 (N) | failures | P(any failure) | two-sided 95 % CI | one-sided 95 % upper |",
          column(RS4, _robust_rows, "rows with p_any, by method"),
          "| {design} | {sum_T0_N:.2f} | {mc_failures:.0f} of {mc_samples:.0f} | {p_any:%.2f} % | "
          "{p_any_ci95_low:%.2f}-{p_any_ci95_high:%.2f} % | {p_any_upper95:%.2f} % |"),
    # -- Main results: what an engineer decides
    Claim("*Which tolerance to tighten* (`studies/tolerance_prices_n4.yaml`, {m} minutes): near-failures",
          {"m": js(TP + "meta.json", "wall_time_s", lambda s: math.ceil(s / 60))}),
    Claim("(the {tail:%.0f} % of verification samples nearest a limit) are {lift:.1f} times as frequent when the "
          "{item} factor of CCL-{ccl} is in its {side} decile, the largest lift of any tolerance",
          {"tail": const("ccl_opt/sizing/attribution.py", "TAIL_SHARE"),
           "lift": column(TP + "attribution_items.csv", lambda d: d.lift.iloc[0], "the first item's lift"),
           "item": column(TP + "attribution_items.csv", lambda d: d["item"].iloc[0], "the first item"),
           "ccl": column(TP + "attribution_items.csv", lambda d: d.top_factor.iloc[0].rsplit("ccl", 1)[1],
                         "the first item's factor's CCL"),
           "side": column(TP + "attribution.csv", lambda d: {"low": "lowest", "high": "highest"}[d.worst_side.iloc[0]],
                          "the first factor's worst side")}),
    Claim("Re-sized from its {base:.2f} N with one change, each design {acc} by its own verification:",
          {"base": cell(TP + "summary.csv", "sum_T0_N", robust=True),
           "acc": column(TP + "tolerance_prices.csv", lambda d: "accepted" if d.accepted.all() else "NOT", "accepted")}),
    Claim("The {neg} row's negative saving (an optimum that rose when a tolerance fell)",
          {"neg": column(TP + "tolerance_prices.csv", lambda d: _one(*d[d.saved_N < 0]["item"]),
                         "the one item whose re-size saved less than nothing")}),
    table("| change | sum T0 (N) | saved (N) | saved |", column(TP + "tolerance_prices.csv", lambda d: d, "every row"),
          "| {change}: {from} -> {to} | {sum_T0_N:.2f} | {saved_N:.2f} | {saved_pct:.1f} % |"),
    Claim("*The price of a failure target, and of certainty* (`studies/price_of_failure_target_n4.yaml`, {m} minutes; "
          "`studies/worst_case_n4.yaml`, {w} minutes): every design accepted only by its own check.",
          {"m": js(PT + "meta.json", "wall_time_s", lambda s: math.ceil(s / 60)),
           "w": js(WC + "meta.json", "wall_time_s", lambda s: math.ceil(s / 60))}),
    table("| target | sum T0 (N) | check | one-sided 95 % upper | accepted |",
          column(PT + "summary.csv", lambda d: d.assign(acc=["yes" if a else "**no**" for a in d.accepted]), "every point"),
          "| {max_failure_probability_as_written} | {sum_T0_N:.2f} | {any_count:.0f} of {verification_samples:.0f} "
          "verification samples fail | {p_any_upper95:%.3g} % | {acc} |"),
    Claim("| every point of the {c}-sigma box (worst case) | {t:.2f} | {f} of {n} fresh box samples and {a} of {ax} axis "
          "extremes fail | - | {h} |",
          {"c": js("studies/worst_case_n4.yaml", "truncate_sigma"), "t": cell(WC + "summary.csv", "sum_T0_N", worst_case=True),
           "f": cell(WC + "summary.csv", "worst_case_check_failures", worst_case=True),
           "n": cell(WC + "summary.csv", "worst_case_check_samples", worst_case=True),
           "a": cell(WC + "summary.csv", "worst_case_check_axis_failures", worst_case=True),
           "ax": column(WC + "worst_case_box.csv", lambda d: 2 * int((d.upper > d.lower).sum()), "2 x factors with a width"),
           "h": column(WC + "summary.csv", lambda d: "holds" if bool(d.worst_case_holds.iloc[0]) else "**does not hold**",
                  "worst_case_holds")}),
    Claim("The worst case costs {r:.1f} times the {p:%.2f} % design",
          {"r": column(WC + "summary.csv", lambda d: d.sum_T0_N.iloc[0] / d.probabilistic_sum_T0_N.iloc[0],
                       "sum T0 over the probabilistic design's"),
           "p": cell(WC + "summary.csv", "probabilistic_max_failure_probability", worst_case=True)}),
    Claim("not a price. Its design is {who}.",
          {"who": column(TP + "summary.csv", lambda d: "the flagship's" if float(d.sum_T0_N.iloc[0]) == float(
              pd.read_csv(ROOT / RS4).query("method == 'nlp_robust'").sum_T0_N.iloc[0]) else "another design",
                         "sum_T0_N against the flagship's robust design")}),
    Claim("The target rows' committed run was made at {rev}, from the flagship's design of that revision, and has not "
          "been re-run", {"rev": js(PT + "meta.json", "git_revision", lambda v: v[:7])}),
    Claim("Its n = {n} rows are the flagship's design.",
          {"n": column("results/robust_sizing/summary.csv", lambda d: _same_robust_design(d), "n, sum_T0_N")}),
    # -- Main results: a user's own wing
    Claim("**A user's own wing** (`studies/size_locked_wing.yaml`, {a} minutes; `studies/robust_locked_wing.yaml`, {b} "
          "minutes): a yoke and {p} panels",
          {"a": js(LW + "meta.json", "wall_time_s", lambda s: math.ceil(s / 60)),
           "b": js(RL + "meta.json", "wall_time_s", lambda s: math.ceil(s / 60)),
           "p": js("studies/size_locked_wing.yaml", "array.n", lambda n: n - 1)}),
    Claim("bearing friction, pulleys of at most {r}, the flagship's tolerances. Nominal: {nom:.2f} N, {ver}. Robust: "
          "{rob:.2f} N, {k:.0f} of {nv:.0f} fail (upper {up:%.2f} %), {acc}, against its nominal design's {rn:.2f} N, "
          "which fails in {pn:%.2f} % of those samples; the paper's rule: {paper:.2f} N.",
          {"r": js("studies/size_locked_wing.yaml", "max_radius"),
           "nom": column(LW + "summary.csv", lambda d: d.sum_T0_N.iloc[0], "sum_T0_N"),
           "ver": column(LW + "summary.csv", lambda d: "verified" if bool(d.verified.iloc[0]) else "NOT verified",
                         "verified"),
           "rn": column(RL + "summary.csv", lambda d: d.nominal_nlp_sum_T0_N.iloc[0], "nominal_nlp_sum_T0_N"),
           "pn": column(RL + "summary.csv", lambda d: d.nominal_nlp_p_any.iloc[0], "nominal_nlp_p_any"),
           "rob": column(RL + "summary.csv", lambda d: d.sum_T0_N.iloc[0], "sum_T0_N"),
           "k": column(RL + "summary.csv", lambda d: d.any_count.iloc[0], "any_count"),
           "nv": column(RL + "summary.csv", lambda d: d.verification_samples.iloc[0], "verification_samples"),
           "up": column(RL + "summary.csv", lambda d: d.p_any_upper95.iloc[0], "p_any_upper95"),
           "acc": column(RL + "summary.csv", lambda d: "accepted" if bool(d.accepted.iloc[0]) else "NOT accepted",
                         "accepted"),
           "paper": column(RL + "summary.csv", lambda d: d.paper_rule_sum_T0_N.iloc[0], "paper_rule_sum_T0_N")}),
    # -- What it is / the Python API
    Claim("# Tables 1-2, pulleys {d[0]:.0f}/{d[1]:.0f} mm", {"d": _paper_pulleys_mm()}),
    Claim("# {scheme} to rtol {rtol:sci}, strands tension-only",
          {"scheme": code("the scheme simulate() picks by default", lambda: "rk6"), "rtol": _simulate_default("rtol")}),
    # -- Main results: robust sizing
    Claim("(`ccl-opt run studies/robust_sizing.yaml`, about {m} minutes on {cpu} cores):",
          {"m": js("results/robust_sizing/meta.json", "wall_time_s", lambda s: math.ceil(s / 60)),
           "cpu": js("results/robust_sizing/meta.json", "cpu_count")}),
    Claim("array, n = {n[0]}..{n[3]}, at a {lim} limit under 1-sigma tolerances (mass {t[mass]}, inertia "
          "{t[inertia]}, springs {t[spring]}, cable stiffness {t[cable_stiffness]}, pretension {t[pretension]}, "
          "{dist}, truncated at {c} sigma)",
          {"n": js("studies/robust_sizing.yaml", "n_values"), "lim": js("studies/robust_sizing.yaml", "max_async"),
           "t": js("studies/robust_sizing.yaml", "tolerances"),
           "dist": js("studies/robust_sizing.yaml", "distribution"),
           "c": js("studies/robust_sizing.yaml", "truncate_sigma")}),
    Claim("accepted only if the one-sided {lvl:%.0f} % Clopper-Pearson upper bound of P(any failure) is at most {p}.",
          {"lvl": _cp_level(), "p": js("studies/robust_sizing.yaml", "max_failure_probability")}),
    table("| n | design | sum T0 (N) | failures | P(any failure) | two-sided 95 % CI | one-sided 95 % upper |",
          column(RS, _robust_rows, "rows with p_any, by n and method"),
          "| {n} | {design} | {sum_T0_N:.2f} | {mc_failures:.0f} of {mc_samples:.0f} | {p_any:%.2f} % | "
          "{p_any_ci95_low:%.2f}-{p_any_ci95_high:%.2f} % | {p_any_upper95:%.2f} % |"),
    Claim("Every robust design is {acc}: ",
          {"acc": column(RS, lambda d: "accepted" if d[d.method == "nlp_robust"].accepted.all() else "NOT", "accepted")},
          rows=column(RS, _robust_shares, "robust sum T0 / paper rule's, per n"),
          row="n = {n}: {share:%.0f} % of the paper rule's pretension", sep=", ", end="."),
    Claim("The paper's rule fails in {p4:%.0f} % of the n = 4 samples and in every n = {all} sample",
          {"p4": cell(RS, "p_any", n=4, method="paper"),
           "all": column(RS, lambda d: _and(d[(d.method == "paper") & (d.p_any == 1.0)].n), "n where p_any = 1")}),
    # -- paper_sizing
    Claim("(`studies/paper_sizing.yaml`, {lim} limit, every design re-simulated",
          {"lim": js("studies/paper_sizing.yaml", "max_async")}),
    Claim("one cable, pretension = each CCL's ideal max tension change, the paper's {d[0]:.0f}/{d[1]:.0f} mm pulleys",
          {"d": _paper_pulleys_mm()}),
    Claim("(k in {k[0]}..{k[1]} N/m, scale {s[0]:g}..{s[1]:g})",
          {"k": js("studies/paper_sizing.yaml", "stiffness_bounds", lambda b: [x.split()[0] for x in b]),
           "s": js("studies/paper_sizing.yaml", "pulley_scale_bounds")}),
    table("| n | sum T0 paper (N) | sum T0 NLP (N) | sum T0 NLP, paper's pulleys (N) | paper design verified |",
          column(PS, _paper_sizing_rows, "sum_T0_N per n and method, the paper design's verified"),
          "| {n} | {paper:.2f} | {nlp:.2f} | {nlp_paper_pulleys:.2f} | {paper_verified} |"),
    # -- Table 3
    Claim("differ by {lo:.1f} % to {hi:+.1f} % (CCL-1: {c1lo:+.1f} % to {c1hi:+.1f} %)",
          {"lo": column(T3, lambda d: d.dev_tau_exact_vs_paper_pct.min(), "min dev_tau_exact_vs_paper_pct"),
           "hi": column(T3, lambda d: d.dev_tau_exact_vs_paper_pct.max(), "max dev_tau_exact_vs_paper_pct"),
           "c1lo": column(T3, lambda d: d[d.ccl == 1].dev_tau_exact_vs_paper_pct.min(), "CCL-1 min"),
           "c1hi": column(T3, lambda d: d[d.ccl == 1].dev_tau_exact_vs_paper_pct.max(), "CCL-1 max")}),
    # -- Tables 4-5
    Claim("flexible max |tau_11| is {lo:.0f}-{hi:.0f} % below the ideal maximum for every n = {n0}..{n1} and design "
          "angle <= {a:g} deg, where the paper reports {plo:.1f}-{phi:.1f} %.",
          {"lo": column(T45, lambda d: _le_25(d).abs_rel_error_pct.min(), "min abs_rel_error_pct, angle <= 2.5"),
           "hi": column(T45, lambda d: _le_25(d).abs_rel_error_pct.max(), "max abs_rel_error_pct, angle <= 2.5"),
           "n0": column(T45, lambda d: d.n.min(), "min n"), "n1": column(T45, lambda d: d.n.max(), "max n"),
           "a": column(T45, lambda d: _le_25(d).async_design_deg.max(), "largest design angle <= 2.5"),
           "plo": column(T45, lambda d: _le_25(d).paper_rel_error_pct.abs().min(), "min |paper_rel_error_pct|"),
           "phi": column(T45, lambda d: _le_25(d).paper_rel_error_pct.abs().max(), "max |paper_rel_error_pct|")}),
    # -- Validation: each tolerance is the bound its test asserts
    Claim("independent kinetic-energy Hessian within {v:sci}", {"v": const("tests/test_mass_matrix.py", "RTOL")}),
    Claim("the deployment time and every max |dF| agree with MuJoCo within {v:%.1f} % for the paper's n = {p[0]} and "
          "{p[1]}, an unequal {u[0]}-body array and a damped array",
          {"v": asserted("test_simulation.py", ("test_mujoco_cross_check_time_and_max_tension",
                                                "test_damped_energy_balance_and_rhda"),
                         each=(r"t_latch_s", r"max_abs_dF_N")),
           "p": _cases_n("paper"), "u": _cases_n("unequal")}),
    Claim("the measured orders of RK4, RK6 and GL4 are {o[0]}, {o[1]} and {o[2]} within {v:g}",
          {"o": _scheme_orders(), "v": asserted("test_simulation.py", ("test_measured_order_matches_theory",),
                                                 each=(r"abs\(o - p\)",))}),
    Claim("every NLP derivative matches central differences within {v:sci} (`tests/" + DERIV + "`, `tests/"
          + SENS + "`)",
          {"v": derived("the one tolerance", _one, const(f"tests/{DERIV}", "TOL"),
                        passed(DERIV, "check_rows_jacobian", 3, defined_in="helpers.py"),
                        passed(SENS, "_check_transcription", 2))}),
    # -- Performance: each cell tied to results/benchmarks/*.json
    Claim("each printing ratios against peers measured in the same run, on {c} cores",
          {"c": Source("environment.cpu_count of every results/benchmarks/<name>.json written by "
                       "benchmarks/bench_<name>.py (reference-value files such as sizing_references.json, "
                       "made by their own script, excluded: no environment of one machine)",
                       lambda: _and(sorted(_bench_cpus())))}),
    Claim("| `size_ccl(paper_array({n}), {lim:g})` (`bench_sizing.py`, run at {rev}: the optimizer before the global "
          "search) | {warm:.2f} s warm, {cold:.2f} s cold "
          "(compilation included) | SLSQP on the compiled right-hand side from the same start: {sl:.1f} s "
          "({r:.2f}x; another local optimum, {more:%.0f} % more pretension) | < {tw} s warm, < {tc} s cold: {v}; "
          "{tr:g}x SLSQP: {vr} |",
          {"n": js(B + "sizing.json", f"{SIZ6}.n"), "lim": js(B + "sizing.json", f"{SIZ6}.max_async_deg"),
           "rev": js(B + "sizing.json", "environment.git_revision", lambda r: r[:7]),
           "warm": js(B + "sizing.json", f"{SIZ6}.ccl_opt.wall_warm_s"),
           "cold": js(B + "sizing.json", f"{SIZ6}.ccl_opt.wall_cold_s"),
           "sl": js(B + "sizing.json", f"{SIZ6}.slsqp.wall_s"),
           "r": js(B + "sizing.json", f"{SIZ6}.comparison.time_ratio_slsqp_over_ccl_warm"),
           "more": js(B + "sizing.json", f"{SIZ6}.comparison.sum_T0_ratio_slsqp_over_ccl", lambda r: r - 1),
           "tw": given(10, "the project's warm target for n = 6 (bench_sizing.py's TARGET_S has no warm target)"),
           "tc": given(20, "the project's cold target for n = 6 (bench_sizing.py's TARGET_S says 60 s)"),
           "v": derived("met if warm < 10 s and cold < 20 s", lambda w, c: _met(w < 10 and c < 20),
                        js(B + "sizing.json", f"{SIZ6}.ccl_opt.wall_warm_s"),
                        js(B + "sizing.json", f"{SIZ6}.ccl_opt.wall_cold_s")),
           "tr": js(B + "sizing.json", "config.target_warm_ratio"),
           "vr": js(B + "sizing.json", f"{SIZ6}.comparison.met_warm_target", _met)}),
    Claim("| robust sizing, paper's n = 4 / n = 6 (`bench_robust.py`, run at {rev}) | {w4:.1f} s / {w6:.1f} s, {acc} | - | "
          "< {t4:,.0f} s / < {t6:,.0f} s: {v} |",
          {"rev": js(B + "robust.json", "environment.git_revision", lambda r: r[:7]),
           "w4": js(B + "robust.json", "cases.4.wall_s"), "w6": js(B + "robust.json", "cases.6.wall_s"),
           "acc": js(B + "robust.json", "cases", lambda c: "every design accepted" if all(
               x["accepted"] for x in c.values()) else "NOT every design accepted"),
           "t4": js(B + "robust.json", "cases.4.target_wall_s"), "t6": js(B + "robust.json", "cases.6.target_wall_s"),
           "v": js(B + "robust.json", "cases", lambda c: _met(all(x["meets_time"] for x in c.values())))}),
    Claim("| `simulate(array)`, n = {n}, {rtol:sci} accuracy (`bench_default_simulate.py`) | {ms:.1f} ms median, "
          "{mn:.1f} ms min (load average {la[0]:.1f}-{la[1]:.1f}); {ir:,.0f} instructions per step with its node "
          "outputs (callgrind; {brev}: {bir:,.0f}); first call on an empty cache {cc:.1f} s of C compilation | "
          "MuJoCo `rollout` at its largest step meeting the same accuracy and its fastest chunk (K = {K}): "
          "{mj:.1f} ms median, {mjn:.1f} ms min ({r:.2f}x; {rn:.2f}x on minima); paper arrays n = {pn}: {pr} | "
          "{t:g}x: {v} |",
          {"n": js(DS, "case.array", lambda a: int(re.match(r"paper_array\((\d+)", a)[1])),
           "rtol": js(DS, "rtol"),
           "ms": js(DS, "simulate.wall_ms"), "mn": js(DS, "simulate.wall_min_ms"),
           "la": js(DS, "environment", _load_range),
           "ir": js(DS, "instructions.this_revision_per_step"), "brev": js(DS, "instructions.base_revision"),
           "bir": js(DS, "instructions.base_revision_per_step"),
           "cc": js(DS, "compile.simulate_cold_compile.seconds"),
           "K": js(DS, "mujoco.best_chunk"),
           "mj": js(DS, "mujoco.wall_ms"), "mjn": js(DS, "mujoco.wall_min_ms"),
           "r": js(DS, "ratio_vs_mujoco.median"), "rn": js(DS, "ratio_vs_mujoco.min"),
           "pn": js(DS, "paper_arrays", lambda p: ", ".join(sorted(p, key=int))),
           "pr": js(DS, "paper_arrays", lambda p: ", ".join(f"{p[k]['ratio']:.2f}x" for k in sorted(p, key=int))),
           "t": js(DS, "ratio_vs_mujoco.target"),
           "v": js(DS, "ratio_vs_mujoco.met", _met)}),
    Claim("| {cases:,}-case Monte Carlo study, n = {n} (`bench_montecarlo.py`) | {cps:.0f} cases/s on {w} workers "
          "(median of {k} fresh pools; load average {la[0]:.1f}-{la[1]:.1f}); robust verification of the n = {vn} "
          "design ({vs:,} samples) on a {vw}-worker Dask cluster {dask:.1f} s | {brev}'s study path in the same "
          "run: {bcps:.0f} cases/s ({rb:.2f}x, rows within {dr:sci1}); MuJoCo's batched rollout of the same arrays on "
          "{th} threads at its largest step meeting the same accuracy: {mj:.2f} s ({rm:.1f}x); the verification "
          "on the local pool: {loc:.1f} s (Dask {rd:.2f}x of it) | {tb:g}x: {vb}; {tm:g}x: {vm}; Dask within "
          "{td:g}x: {vd} |",
          {"cases": js(MCB, "study_path.samples"),
           "n": js("studies/montecarlo_paper_n4.yaml", "array.paper.n"),  # the study bench_montecarlo.py runs
           "cps": js(MCB, "study_path.this.cases_per_s"), "w": js(MCB, "study_path.workers"),
           "k": js(MCB, "study_path.this.walls_s", len),
           "la": js(MCB, "environment", _load_range),
           "vn": js(MCB, "robust_verification.design", lambda f: int(re.search(r"_n(\d+)\.csv$", f)[1])),
           "vs": js(MCB, "robust_verification.samples"), "vw": js(MCB, "robust_verification.workers"),
           "dask": js(MCB, "robust_verification.dask.median_s"),
           "brev": js(MCB, "study_path.base.revision"), "bcps": js(MCB, "study_path.base.cases_per_s"),
           "rb": js(MCB, "study_path.study_path_vs_base"),
           "dr": js(MCB, "study_path.rows_vs_base", _rows_within),
           "th": js(MCB, "mujoco.threads"), "mj": js(MCB, "mujoco.rollout_s"),
           "rm": js(MCB, "study_path_vs_mujoco"),
           "loc": js(MCB, "robust_verification.local_pool.median_s"),
           "rd": js(MCB, "robust_verification.dask_vs_local"),
           "tb": js(MCB, "targets.study_path_vs_base"),
           "vb": js(MCB, "", lambda d: _met(d["study_path"]["study_path_vs_base"]
                                            >= d["targets"]["study_path_vs_base"])),
           "tm": js(MCB, "targets.study_path_vs_mujoco"),
           "vm": js(MCB, "", lambda d: _met(d["study_path_vs_mujoco"] >= d["targets"]["study_path_vs_mujoco"])),
           "td": js(MCB, "targets.dask_vs_local_max"),
           "vd": js(MCB, "", lambda d: _met(d["robust_verification"]["dask_vs_local"]
                                            <= d["targets"]["dask_vs_local_max"]))}),
    Claim("| stiff cables, n = {n}, k = {k0:sci} / {k1:sci} N/m (`bench_default_simulate.py`) | {w0:.2f} s / "
          "{w1:.1f} s | - | {t:g} s: {v}; k = {k1:sci} within rtol of the rigid limit: t_deploy {ty} ({dt:sci1}), "
          "max \\|dF\\| {fy} (the array goes {sl}; see docs/performance.md) |",
          {"n": js(B + "default_simulate.json", f"{STIFF}[0].n"),
           "k0": js(B + "default_simulate.json", f"{STIFF}[0].k_N_per_m"),
           "k1": js(B + "default_simulate.json", f"{STIFF}[1].k_N_per_m"),
           "w0": js(B + "default_simulate.json", f"{STIFF}[0].wall_s"),
           "w1": js(B + "default_simulate.json", f"{STIFF}[1].wall_s"),
           "t": const("benchmarks/bench_default_simulate.py", "STIFF_TARGET_S"),
           "v": js(B + "default_simulate.json", STIFF, lambda rows: _met(all(r["under_target_s"] for r in rows))),
           "ty": js(B + "default_simulate.json", "", lambda d: "yes" if d["stiff"]["rows"][1]["rel_diff_t_vs_rigid"]
                    < d["rtol"] else "no"),
           "dt": js(B + "default_simulate.json", f"{STIFF}[1].rel_diff_t_vs_rigid"),
           "fy": js(B + "default_simulate.json", "", lambda d: "yes" if max(d["stiff"]["rows"][1]["rel_diff_dF_vs_rigid"])
                    < d["rtol"] else "no"),
           "sl": js(B + "default_simulate.json", f"{STIFF}[1].slack", lambda s: "slack" if s else "not slack")}),
    # -- Design studies
    Claim("**Exit codes**: {ok} success; {crit} a study that ran but failed its criteria",
          {"ok": _exit("EXIT_OK"), "crit": _exit("EXIT_CRITERIA")}),
    Claim("Monte Carlo over its failure probability); {inp} bad input (one line", {"inp": _exit("EXIT_INPUT")}),
    Claim("or a full disk); {internal} an internal error; {i}/{t}/{h} interrupted by SIGINT/SIGTERM/SIGHUP.",
          {"internal": _exit("EXIT_INTERNAL"), "i": _signal_exit("SIGINT"), "t": _signal_exit("SIGTERM"),
           "h": _signal_exit("SIGHUP")}),
]

#: Phrases whose numbers claim nothing, by reason. Each must occur in the README.
NON_CLAIMS: dict[str, list[str]] = {
    "hand-measured durations of the commands (no committed record)": [
        "runs the test suite (6-8 minutes on 2 cores)",
    ],
    "equation and table numbers of the seed paper": [
        "(Eqs. 1-29)", "(Eqs. 30-50)", "# Eqs. 40-45 (or \"cubic\", Eqs. 46-49)", "# Eq. 50", "*Paper*: Eq. 50 on CCL-1",
        "**Tables 4-5: the paper's claim", "(Tables 1-2)", "(symbolic Eqs. 21-29", "`ideal` (Eqs. 30-50)",
        "**Table 3 is not reproduced**", "at the Eq. 50 stiffness", "(the Table 3 gap analysis)",
        "for the Table 3 gap analysis",
    ],
    "a scheme's name": ["Gauss-Legendre 4)"],
    "example inputs of the Python API": [
        "ccl_opt.paper_array(4)", "eq50_stiffness(peaks.tau_max_Nm[0], 0.05, 0.025, async_deg=2.5)",
        "pretension_N=40.0))", "size_ccl(arr, max_async_deg=2.5)",
        "Tolerances(mass=0.03, inertia=0.05, spring=0.1, cable_stiffness=0.1, pretension=0.1) # 1 sigma",
        "size_ccl(ccl_opt.paper_array(3), 2.5, tolerances=tol)",
    ],
    "examples of the study-file syntax": [
        "(`mass: 11.95 kg`, `length: 1260 mm`, `spring: 2.7 N*mm/deg`)",
        "also `3 %`", "`overrides: [{body: 4, length: 1890 mm}]`", "`{eq50: 2.5 deg}`",
    ],
}


# --------------------------------------------------------------------------- checker

#: a number: digits not glued to a word or a dotted name (RK4, ccl2, n4, CCL-1, v0.1)
NUMBER = re.compile(r"(?<![\w.])(?<![A-Za-z]-)\d+(?:[.,]\d+)*(?:e[-+]?\d+)?|(?<=\.\.)\d+")


def _normalize(text: str) -> tuple[str, list[int]]:
    """Whitespace runs collapsed to one space (Markdown wraps lines anywhere), and the
    README line of every character of the result."""
    out, lines, line, space = [], [], 1, False
    for ch in text:
        if ch.isspace():
            if ch == "\n":
                line += 1
            if not space:
                out.append(" ")
                lines.append(line)
            space = True
        else:
            out.append(ch)
            lines.append(line)
            space = False
    return "".join(out), lines


def _occurrences(norm: str, phrase: str) -> list[tuple[int, int]]:
    phrase = re.sub(r"\s+", " ", phrase)
    spans, i = [], norm.find(phrase)
    while i >= 0:
        spans.append((i, i + len(phrase)))
        i = norm.find(phrase, i + 1)
    return spans


def problems(text: str) -> list[str]:
    """Everything wrong with README text ``text``: claims not found, non-claim phrases not
    found, numbers covered by neither."""
    norm, lines = _normalize(text)
    out, covered = [], []
    for c in CLAIMS:
        try:
            exp = c.expected()
        except Exception as exc:  # a source that cannot be read is a failure too
            out.append(f"claim {c.text[:60]!r}: its source failed: {type(exc).__name__}: {exc} ({c.where()})")
            continue
        spans = _occurrences(norm, exp)
        if not spans:
            rows = [r for r in c.lines() if not _occurrences(norm, r)] if c.rows is not None else [exp]
            out += [f"README does not say {r!r}\n    (from {c.where()})" for r in rows or [exp]]
        covered += spans
    for reason, phrases in NON_CLAIMS.items():
        for ph in phrases:
            spans = _occurrences(norm, ph)
            if not spans:
                out.append(f"non-claim phrase {ph!r} ({reason}) is not in the README: update NON_CLAIMS")
            covered += spans
    for m in NUMBER.finditer(norm):
        if not any(a <= m.start() and m.end() <= b for a, b in covered):
            ctx = norm[max(0, m.start() - 40):m.end() + 40]
            out.append(f"README line {lines[m.start()]}: number {m.group()!r} is neither a claim nor listed: ...{ctx}...")
    return out


# --------------------------------------------------------------------------- tests

def test_every_number_in_the_readme_is_tied_to_its_source_or_listed():
    found = problems(README)
    assert not found, "README.md and its sources disagree:\n" + "\n".join(found)


@pytest.mark.parametrize("old,new", [
    # a result sentence changed, and a number added to a sentence
    ("The paper's rule fails in 13 % of the n = 4", "The paper's rule fails in 15.7 % of the n = 4"),
    ("(a strand goes slack); the nominal optimum", "(a strand goes slack, 5.2 % more); the nominal optimum"),
    # a cell of a results table and one of the Performance table
    ("| 4 | paper rule | 110.51 |", "| 4 | paper rule | 110.52 |"),
    ("| 4 | robust NLP (accepted) | 42.58 | 4 of 6279", "| 4 | robust NLP (accepted) | 42.58 | 5 of 6279"),
    ("Its n = 4 rows are the flagship's design.", "Its n = 4 rows are the flagship's design (42.58 N)."),
    ("(a few\nminutes of study, plus the install", "(a few\nminutes (3) of study, plus the install"),
    ("| 37.17 | 5.41 | 12.7 % |", "| 37.17 | 5.41 | 12.8 % |"),
    ("4.4 times as frequent when", "4.5 times as frequent when"),
    ("17.8 ms median", "11.3 ms median"),
    ("(1.62x, rows within 3.2e-16)", "(1.62x, rows within 3.2e-15)"),
    ("(0.58x; another local optimum", "(0.85x; another local optimum"),
    # a tolerance and a target
    ("agree with MuJoCo\nwithin 0.1 %", "agree with MuJoCo\nwithin 0.2 %"),
    ("central differences within 1e-6", "central differences within 1e-7"),
    ("< 300 s / < 1,200 s: met", "< 300 s / < 1,500 s: met"),
    # a non-claim number and a verdict word tied to a JSON flag
    ("(Eqs. 1-29)", "(Eqs. 1-28)"),
    ("10x: not met", "10x: met"),
    ("Robust: 155.67 N, 7 of 6279", "Robust: 155.67 N, 6 of 6279"),
    ("Nominal: 47.34 N, verified.", "Nominal: 47.34 N, NOT verified."),
])
def test_planted_changes_are_caught(old, new):
    assert old in README, old
    assert not problems(README), "the real README must pass first"
    assert problems(README.replace(old, new, 1)), f"changing {old!r} to {new!r} went unnoticed"


def test_a_changed_tolerance_in_a_test_is_caught(monkeypatch):
    """The README's tolerance is the test's asserted bound: a test that asserts another
    bound than the README says fails the check."""
    src = _read("tests/test_simulation.py")
    assert src.count("< 1e-3") >= 4
    monkeypatch.setitem(_READ_OVERRIDES, "tests/test_simulation.py", src.replace("< 1e-3", "< 2e-3", 1))
    assert any("bounds" in p or "within" in p for p in problems(README))


def test_a_derivative_check_with_another_tolerance_is_caught(monkeypatch):
    """The README's derivative tolerance is the one every derivative check passes: one
    transcription check called with another tolerance fails the check."""
    src, call = _read(f"tests/{SENS}"), "_check_transcription(prob, w, 1e-6)"
    assert src.count(call) >= 2
    monkeypatch.setitem(_READ_OVERRIDES, f"tests/{SENS}", src.replace(call, call.replace("1e-6", "1e-5"), 1))
    assert any("derivative" in p and "expected one" in p for p in problems(README))
