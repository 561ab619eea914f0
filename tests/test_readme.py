"""The README cannot drift from the committed results: every number its "Main results"
section quotes is recomputed here from the committed folders under results/ (or, for
the validation paragraph, found as the tolerance of the named test), and every decimal
number or percentage of that section must be one of those recomputed strings or an
input of the named study file.

When a study is rerun and its numbers change, this test fails until the README says
the new numbers.
"""

from __future__ import annotations

import re
from pathlib import Path

import pandas as pd
import yaml

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
README = (ROOT / "README.md").read_text(encoding="utf-8")


def section(title: str) -> str:
    start = README.index(f"## {title}\n")
    end = README.find("\n## ", start + 1)
    return README[start:end if end > 0 else None]


def pct_range(x: pd.Series, f: str = ".0f", signed: bool = False) -> tuple[str, str]:
    x = x.dropna()
    spec = ("+" if signed else "") + f
    return format(float(x.min()), spec), format(float(x.max()), spec)


ROBUST_LABEL = {"paper": "paper rule", "nlp": "nominal NLP", "nlp_robust": "robust NLP"}


def robust_rows() -> list[str]:
    """The robust-sizing table: per n and design, sum T0 and P(any failure) on the shared
    independent samples (results/robust_sizing/summary.csv)."""
    s = pd.read_csv(RESULTS / "robust_sizing" / "summary.csv")
    s = s[s.p_any.notna()].copy()
    s["order"] = s.method.map({"paper": 0, "nlp": 1, "nlp_robust": 2})
    out = []
    for r in s.sort_values(["n", "order"]).itertuples():
        lab = ROBUST_LABEL[r.method]
        if r.method == "nlp_robust":
            lab += " (accepted)" if bool(r.accepted) else " (**not accepted**)"
        out.append(f"| {r.n} | {lab} | {r.sum_T0_N:.2f} | {int(r.mc_failures)} of {int(r.mc_samples)} | "
                   f"{100 * r.p_any:.2f} % | {100 * r.p_any_ci95_low:.2f}-{100 * r.p_any_ci95_high:.2f} % | "
                   f"{100 * r.p_any_upper95:.2f} % |")
    return out


def claims() -> list[str]:
    """The strings the README must contain, each computed from the committed results."""
    out: list[str] = robust_rows()
    rob = yaml.safe_load((ROOT / "studies" / "robust_sizing.yaml").read_text())
    t = rob["tolerances"]
    out.append(f"most {rob['max_failure_probability']}.")
    out.append(f"(mass {t['mass']}, inertia {t['inertia']}, springs {t['spring']},\ncable stiffness "
               f"{t['cable_stiffness']}, pretension {t['pretension']}, {rob['distribution']}, truncated at "
               f"{rob['truncate_sigma']} sigma)")
    assert rob["max_async"] == "2.5 deg"
    rs = pd.read_csv(RESULTS / "robust_sizing" / "summary.csv").set_index(["n", "method"])
    for n in sorted({k[0] for k in rs.index}):
        if (n, "nlp_robust") in rs.index:
            share = rs.loc[(n, "nlp_robust"), "sum_T0_N"] / rs.loc[(n, "paper"), "sum_T0_N"]
            out.append(f"n = {n}: {100 * share:.0f} % of the paper rule's pretension")
    # paper_sizing: sum T0 of each n and method, and the paper design's verification
    s = pd.read_csv(RESULTS / "paper_sizing" / "summary.csv")
    for n in sorted(s.n.unique()):
        g = s[s.n == n].set_index("method")
        verified = "yes" if bool(g.loc["paper", "verified"]) else "no: a strand goes slack"
        out.append(f"| {n} | {g.loc['paper', 'sum_T0_N']:.2f} | {g.loc['nlp', 'sum_T0_N']:.2f} | "
                   f"{g.loc['nlp_paper_pulleys', 'sum_T0_N']:.2f} | {verified} |")
    assert s[s.method != "paper"].verified.all(), "the README says every NLP design is verified"
    study = yaml.safe_load((ROOT / "studies" / "paper_sizing.yaml").read_text())
    out.append(f"{study['max_async'].split()[0]} deg")
    # montecarlo_paper_n4: probabilities with their intervals, the tolerances
    p = pd.read_csv(RESULTS / "montecarlo_paper_n4" / "probabilities.csv").set_index("event")

    def prob(ev: str, f: str) -> str:
        r = p.loc[ev]
        return (f"{100 * r.probability:{f}} % (95 % CI {100 * r.ci95_low:{f}}-{100 * r.ci95_high:{f}} %)"
                if ev == "slack" else f"{100 * r.probability:{f}} % ({100 * r.ci95_low:{f}}-{100 * r.ci95_high:{f}} %)")

    out.append(f"P(slack) = {prob('slack', '.1f')}")
    out.append(f"P(async > 2.5 deg) = {prob('async_broken', '.1f')}")
    mc = yaml.safe_load((ROOT / "studies" / "montecarlo_paper_n4.yaml").read_text())
    assert mc["samples"] == int(p.loc["slack", "samples"]) == 1000
    t = mc["tolerances"]
    out.append(f"mass {t['mass']}, inertia {t['inertia']}, springs {t['spring']}, cable\nstiffness "
               f"{t['cable_stiffness']}, pretension {t['pretension']}")
    # paper_table3: the range of the exact maxima's deviation from Table 3, and CCL-1's
    t3 = pd.read_csv(RESULTS / "paper_table3" / "table3.csv")
    lo, hi = pct_range(t3.dev_tau_exact_vs_paper_pct, ".1f", signed=False)
    hi = format(float(t3.dev_tau_exact_vs_paper_pct.max()), "+.1f")
    out.append(f"{lo} % to {hi} %")
    c1 = t3[t3.ccl == 1].dev_tau_exact_vs_paper_pct
    out.append(f"(CCL-1: {float(c1.min()):+.1f} % to {float(c1.max()):+.1f} %)")
    # paper_table45: flexible vs ideal and the paper's own errors, angles <= 2.5 deg
    t45 = pd.read_csv(RESULTS / "paper_table45" / "table45.csv")
    sel = t45[t45.async_design_deg <= 2.5 + 1e-12]
    assert (sel.rel_error_pct < 0).all(), "the README says 'below' the ideal maximum"
    lo, hi = pct_range(sel.abs_rel_error_pct, ".0f")
    out.append(f"{lo}-{hi} % below the ideal maximum")
    lo, hi = pct_range(sel.paper_rel_error_pct.abs(), ".1f")
    out.append(f"the paper reports {lo}-{hi} %")
    return out


#: Validation paragraph: (string in the README, test file, string in that test file).
TOLERANCES = [
    ("within 1e-10", "test_mass_matrix.py", "RTOL = 1e-10"),
    ("within 0.1 %", "test_simulation.py", "< 1e-3"),
    ("4, 6 and 4\nwithin 0.35", "test_simulation.py", "< 0.35"),
    ("within 1e-6", "test_sizing.py", "/ scale < 1e-6"),
]


def test_every_result_the_readme_quotes_matches_the_committed_results():
    text = section("Main results")
    missing = [c for c in claims() if c not in text]
    assert not missing, "README 'Main results' out of date; expected:\n" + "\n".join(missing)


def test_every_validation_tolerance_is_the_one_its_test_asserts():
    text = section("Main results")
    for readme, test_file, in_test in TOLERANCES:
        assert readme in text, readme
        assert in_test in (ROOT / "tests" / test_file).read_text(), (test_file, in_test)


def test_no_number_in_the_results_section_is_unaccounted_for():
    """Every decimal number and percentage of 'Main results' comes from a claim above."""
    text = section("Main results")
    known = " ".join(claims()) + " " + " ".join(r for r, _, _ in TOLERANCES)
    inputs = {"0.5", "2.5", "1,000"}  # study inputs: pulley scale bound, async limit, samples
    for tok in re.findall(r"[-+]?\d+\.\d+(?: %)?|\d+(?:\.\d+)? %", text):
        bare = tok.replace(" %", "")
        assert tok in known or bare in inputs or bare in known, f"README number {tok!r} is not checked"


def test_claims_fail_on_a_changed_result(monkeypatch):
    """The check can fail: a README with one number changed is caught."""
    import sys

    bad = README.replace("110.51", "110.52")
    assert bad != README
    monkeypatch.setattr(sys.modules[__name__], "README", bad)
    text = section("Main results")
    assert any(c not in text for c in claims())
