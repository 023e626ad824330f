"""Pure functions of the reproduction report (``python -m analysis.reproduce``): match statistics, the
mechanism checks, the paper's numbers, and ``report.md`` rendered from the ``results.json`` data.

Nothing here runs a simulation. Matches are any objects with the attributes of
:class:`actors.matches.MatchRecord` (``outcome``, ``side``, ``read``, ``t_commit``, ``t_contact``,
``keeper_fell``, ``estimator_reads``); rates are :class:`analysis.stats.Count` with central Jeffreys 95 %
intervals.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from analysis.repro_reactive import PAPER_EXTRAS
from analysis.stats import Count, fisher_exact_2x2

LEVEL = 0.95
READABLE = 0.8          # mechanism check (a): accuracy that counts as "readable"
BETA_CHECK_PROB = 0.95  # mechanism check (b): posterior probability that coverage falls from lowest to highest β

#: The paper's numbers (Sec. IV), by the key under which ours appear in ``results.json``.
PAPER: dict[str, Any] = {
    "probe": {"capability_at_0.8m": 0.948, "capability_at_0.5m": 0.020, "sep_at_tc_m": 0.64,
              "tau_c_s": 0.29, "eta_sensitivity_s": 0.035, "readability": 0.92, "readability_lead_s": 0.5},
    "beta_replay": {"betas": [0.8, 0.9, 1.0], "M_G": [0.130, None, 0.005], "delta_hat": [0.542, 0.473, 0.417],
                    "coverage": [{"value": 0.741, "n": 58}, None, {"value": 0.474, "n": 57}]},
    "responders": {"A": {"episodes": 924, "read": 0.367, "save": 0.240, "lo": 0.212, "hi": 0.268},
                   "D": {"episodes": 1081, "read": 0.732, "save": 0.246, "lo": 0.220, "hi": 0.272},
                   "E": {"episodes": 1050, "read": 0.456, "save": 0.422, "lo": 0.392, "hi": 0.452},
                   "F": {"episodes": 1041, "read": 0.722, "save": 0.472, "lo": 0.442, "hi": 0.502}},
    "feint": {"deferral": 0.736, "follow_early_read": 0.502},
    "league_table_ii": {"p1": "16/21", "p2": "2/3", "runs": {
        "v1": {"pC": "43/58", "m": 0.850, "mu_bar": [0.86, 0.50, 1.00], "gain": [0.000, 0.000, 0.112], "p_m_gt_mu": 0.51},
        "v2": {"pC": "24/36", "m": 0.917, "mu_bar": [0.57, 0.50, 1.00], "gain": [0.042, 0.000, 0.191], "p_m_gt_mu": 0.78}}},
}


def league_table_markdown(t: dict[str, Any]) -> list[str]:
    """The Table II section from ``results["league_table_ii"]`` (written by ``reproduce --league-table``)."""
    paper = PAPER["league_table_ii"]
    out = ["\n## League runs: Table II from their own traces\n",
           "Coverage cells pooled over every traced iteration of each league run (the keeper's body at first "
           "contact: committed to the ball's side p̃1, to the other side p̃2, still ready p̃C), p̃1 and p̃2 shared "
           f"across runs, Jeffreys posteriors through μ̄ and Expl(m) ({t['draws']} draws, seed {t['seed']}; "
           "`python -m analysis.reduced_game from-runs RUN...`). "
           f"Pooled p̃1 = {t['p1']}, p̃2 = {t['p2']} (paper {paper['p1']}, {paper['p2']}).\n",
           "| run | directory | traced iterations / episodes | p̃C paper | p̃C ours | m paper | m ours | "
           "μ̄ paper | μ̄ ours [95 % CrI] | gain paper | gain ours | P(m > μ̄) paper | ours |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for label, run in t["runs"].items():
        pp = paper["runs"].get(label, {})
        mu, g = run["mu_bar"], run["gain"]
        pmu = f"{pp['mu_bar'][0]:.2f} [{pp['mu_bar'][1]:.2f}, {pp['mu_bar'][2]:.2f}]" if pp else "—"
        pg = f"{pp['gain'][0]:.3f} [{pp['gain'][1]:.3f}, {pp['gain'][2]:.3f}]" if pp else "—"
        out.append(f"| {label} | `{run['dir']}` | {run['iterations']} / {run['episodes']} | {pp.get('pC', '—')} | "
                   f"{run['pC']} | {pp.get('m', '—')} | {run['m']:.3f} | {pmu} | "
                   f"{mu['median']:.2f} [{mu['lo']:.2f}, {mu['hi']:.2f}] | {pg} | "
                   f"{g['median']:.3f} [{g['lo']:.3f}, {g['hi']:.3f}] | {pp.get('p_m_gt_mu', '—')} | "
                   f"{run['p_m_gt_mu']:.2f} |")
    for label in paper["runs"]:
        if label not in t["runs"]:
            out.append(f"\n**{label} not run here**: Table II compares {', '.join(paper['runs'])}; this report has "
                       f"{', '.join(t['runs'])} only.")
    if "compare" in t:
        c = t["compare"]
        out.append(f"\nRun b vs run a: P(p̃C lower) = {c['p_pc_lower']:.2f}, P(μ̄ lower) = {c['p_mu_lower']:.2f}, "
                   f"P(gain higher) = {c['p_gain_higher']:.2f} (paper v2 vs v1: 0.78, 0.87, 0.74).")
    out.append("\n**Differs:** the cells are the league's own, so they carry what the league learned: "
               + t["sentence"])
    if t.get("figure"):
        out.append(f"\n![league posterior]({t['figure']})")
    return out


def league_table_sentence(t: dict[str, Any]) -> str:
    """A plain sentence on what the pooled cells say about the learned keeper."""
    k1, n1 = (int(x) for x in t["p1"].split("/"))
    k2, n2 = (int(x) for x in t["p2"].split("/"))
    pcs = [tuple(int(x) for x in r["pC"].split("/")) for r in t["runs"].values()]
    kc, ready = sum(k for k, _ in pcs), sum(n for _, n in pcs)
    total = n1 + n2 + ready
    head = (f"of the {total} traced episodes that fall in a cell the keeper was committed to the wrong side at contact "
            f"in {n2} ({n2 / total:.0%}) and still ready in {ready} ({ready / total:.0%}), saving {kc}/{ready} from "
            f"there; committed to the ball's side it saved {k1}/{n1}.")
    if kc == 0:
        return head + (" The league's keeper has not learned to wait and read: with p̃C at 0 in every run the ceiling "
                       "μ̄ sits at its uniform bound 1/K, so the posterior says what the learned keeper does (its "
                       "deferral is worth nothing), not what the body allows (DIC-Map's interventional p_C).")
    share = kc / ready
    waited = ("Where the learned keeper waited it mostly read the side and saved" if share >= 0.6 else
              "Where the learned keeper waited it saved about as often as not" if share >= 0.4 else
              "Even where the learned keeper waited it seldom saved")
    return head + (f" {waited}; these cells say what the learned keeper does (how often it waits, issue 10) rather "
                   "than what the body allows (DIC-Map's interventional p_C).")


V2_NOT_RUN = "league run v2 (β 0.9) for Table II (`reproduce --league-table DIR RUN_V1 RUN_V2` takes it once run)"
LEAGUE_NOT_RUN = ("learned league responders/initiators under the protocols (`reproduce --league-protocols DIR RUN` "
                  "plays a league run's newest keeper and shooter in them)")
NOT_BUILT = (LEAGUE_NOT_RUN, V2_NOT_RUN)


def league_protocols_markdown(lp: dict[str, Any], responders: dict[str, Any]) -> list[str]:
    """The section of ``results["league_protocols"]`` (``reproduce --league-protocols``): the league keeper
    beside the scripted responders against the same initiators, the league shooter beside the scripted
    initiators against the same responders."""
    out = [f"\n## Learned league policies under the protocols (`{lp['run']}`)\n",
           f"`python -m analysis.reproduce --league-protocols DIR {lp['run']} {lp['episodes']}`: the run's newest "
           f"keeper (responder member {lp['responder_member']}) and shooter (initiator member "
           f"{lp['initiator_member']}) at the run's β {lp['beta']}, {lp['episodes']} episodes per cell. The league "
           "keeper is cut into the coverage cells by its body at contact (p̃1: committed to the ball's side, p̃2: "
           "to the other, p̃C: still ready); the scripted responders' rows are this report's.\n",
           "| initiator | responder | save rate | p̃1 | p̃2 | p̃C |", "|---|---|---|---|---|---|"]
    for ini, row in lp["keeper"].items():
        cells = row["coverage_cells"]
        out.append(f"| {ini} | league keeper | {_c(row['save_rate'])} | {_c(cells['p1'])} | {_c(cells['p2'])} | "
                   f"{_c(cells['pC'])} |")
        for name in ("A", "D"):
            scripted = responders.get(f"{name}/{ini}")
            if scripted:
                out.append(f"| {ini} | {name} | {_c(scripted['save'])} | | | |")
    out += ["", "| initiator | responder | keeper save rate | revisions per episode | read accuracy |",
            "|---|---|---|---|---|"]
    for resp, row in lp["shooter"].items():
        out.append(f"| league shooter | {resp} | {_c(row['save'])} | {_f(row['revisions_per_episode'], 2)} | "
                   f"{_c(row['read_accuracy'])} |")
        for ini in ("nominal", "feint", "reactive"):
            scripted = responders.get(f"{resp}/{ini}")
            if scripted:
                out.append(f"| {ini} | {resp} | {_c(scripted['save'])} | {_f(scripted['revisions_per_episode'], 2)} | "
                           f"{_c(scripted['read_accuracy'])} |")
    for resp, why in (lp.get("not_played") or {}).items():
        out.append(f"| league shooter | {resp} | not played: {why} | | |")
    out.append("\n" + league_protocols_sentence(lp, responders))
    return out


def league_protocols_sentence(lp: dict[str, Any], responders: dict[str, Any]) -> str:
    """Plain words on what the learned policies do in the protocols, from the numbers."""
    k = lp["keeper"]
    parts = []
    if "nominal" in k and "reactive" in k:
        nom, rea = k["nominal"]["save_rate"], k["reactive"]["save_rate"]
        a = responders.get("A/reactive")
        parts.append(f"The league keeper saves {nom['value']:.2f} against the nominal shooter and {rea['value']:.2f} "
                     f"against the reactive one" + (f" (scripted A: {a['save']['value']:.2f})" if a else "") + ".")
        pc = k["nominal"]["coverage_cells"]["pC"]
        if pc and pc["n"]:
            parts.append(f"Still ready at contact it saved {pc['k']}/{pc['n']} against the nominal shooter; it "
                         f"committed before contact in {k['nominal']['save_rate']['n'] - pc['n']} of "
                         f"{k['nominal']['save_rate']['n']} episodes.")
    for name, row in lp["shooter"].items():
        scripted = next(((ini, responders[f"{name}/{ini}"]) for ini in ("nominal", "reactive")
                         if f"{name}/{ini}" in responders), None)
        parts.append(f"Against responder {name} the league shooter, revising {row['revisions_per_episode']:.1f} times "
                     f"an episode, concedes a save rate of {row['save']['value']:.2f}"
                     + (f" (the {scripted[0]} shooter: {scripted[1]['save']['value']:.2f})" if scripted else "") + ".")
    return " ".join(parts)



# ============================================================================================ counts
def count_json(c: Count | None) -> dict[str, Any] | None:
    """``{"value", "k", "n", "lo", "hi"}`` of a count with its Jeffreys 95 % interval (None stays None)."""
    if c is None:
        return None
    ci = c.jeffreys(LEVEL)
    return {"value": c.rate, "k": c.k, "n": c.n, "lo": ci.lo, "hi": ci.hi}


def _count(k: int, n: int) -> Count | None:
    return Count(int(k), int(n)) if n > 0 else None


def committed_before_contact(m: Any) -> bool:
    """The responder committed at a decision before the first foot–ball contact."""
    return m.read >= 0 and math.isfinite(m.t_contact) and m.t_commit < m.t_contact


def deferred(m: Any) -> bool:
    """The responder took the deferral option: it did not commit on the estimator's confidence (it waited for
    its deadline or the ball's flight, or never committed)."""
    return m.read_how != "confidence"


def outcome_rates(matches: Sequence[Any]) -> dict[str, dict[str, Any] | None]:
    """Save, goal, miss, (shooter) fall and keeper-fell rates over all matches."""
    n = len(matches)
    out: dict[str, dict[str, Any] | None] = {}
    for name in ("save", "goal", "miss", "fall", "timeout"):
        out[name] = count_json(_count(sum(m.outcome == name for m in matches), n))
    out["keeper_fell"] = count_json(_count(sum(bool(m.keeper_fell) for m in matches), n))
    return out


def read_accuracy(matches: Sequence[Any], k: int) -> Count | None:
    """Share of matches ending in an aim region whose responder read equals the final side (no read: wrong)."""
    ended = [m for m in matches if 0 <= m.side < k]
    return _count(sum(m.read == m.side for m in ended), len(ended))


def deferral_coverage(matches: Sequence[Any]) -> Count | None:
    """Saves among matches with a contact in which the responder took the deferral option (:func:`deferred`);
    None when none did."""
    ms = [m for m in matches if math.isfinite(m.t_contact) and deferred(m)]
    return _count(sum(m.outcome == "save" for m in ms), len(ms))


def responder_summary(matches: Sequence[Any], k: int) -> dict[str, Any]:
    """One row of the responder table: episodes, read accuracy, deferral share, outcome rates, revisions."""
    n = len(matches)
    revisions = [getattr(m, "revisions", 0) for m in matches]
    with_contact = [m for m in matches if math.isfinite(m.t_contact)]
    return {"episodes": n, "read_accuracy": count_json(read_accuracy(matches, k)),
            "deferred": count_json(_count(sum(deferred(m) for m in with_contact), len(with_contact))),
            "uncommitted_at_contact": count_json(_count(sum(not committed_before_contact(m) for m in with_contact),
                                                        len(with_contact))),
            "deferral_coverage": count_json(deferral_coverage(matches)),
            "revisions_per_episode": float(np.mean(revisions)) if n else None, **outcome_rates(matches)}


# ======================================================================================= readability
@dataclass(frozen=True)
class LeadAccuracy:
    """Estimator accuracy at decisions whose lead falls in ``[lo, hi)`` (mean realised lead ``lead``, mean
    confidence ``max ŷ`` in ``confidence``)."""

    lo: float
    hi: float
    lead: float
    count: Count
    confidence: float = math.nan


#: Lead-bin edges (s): every decision period up to 1 s before contact, then half seconds over the run-up.
LEAD_EDGES = tuple(round(0.1 * i, 1) for i in range(10)) + tuple(1.0 + 0.5 * i for i in range(10))


def accuracy_vs_lead(matches: Iterable[Any], k: int, edges: Sequence[float] = LEAD_EDGES) -> list[LeadAccuracy]:
    """Accuracy of the estimator's ``argmax ŷ`` against the final side, binned by lead before contact into
    ``[edges[i], edges[i+1])`` (ascending; only matches ending in an aim region; empty bins left out)."""
    e = np.asarray(edges, float)
    if e.ndim != 1 or len(e) < 2 or np.any(np.diff(e) <= 0) or e[0] < 0:
        raise ValueError("edges must be ascending, non-negative and at least two")
    n = len(e) - 1
    hits, total = np.zeros(n, int), np.zeros(n, int)
    lead_sum, conf_sum = np.zeros(n), np.zeros(n)
    for m in matches:
        if not 0 <= m.side < k:
            continue
        for lead, pred, conf in m.estimator_reads:
            i = int(np.searchsorted(e, lead, side="right")) - 1
            if not 0 <= i < n:
                continue
            hits[i] += int(pred == m.side)
            total[i] += 1
            lead_sum[i] += lead
            conf_sum[i] += conf
    return [LeadAccuracy(float(e[i]), float(e[i + 1]), float(lead_sum[i] / total[i]),
                         Count(int(hits[i]), int(total[i])), float(conf_sum[i] / total[i]))
            for i in range(n) if total[i] > 0]


def readable_lead(curve: Sequence[LeadAccuracy], level: float = READABLE) -> float | None:
    """The largest lead from which the accuracy stays ``>= level`` at every shorter lead up to contact
    (None when the bin nearest contact is already below ``level``)."""
    best = None
    for b in sorted(curve, key=lambda b: b.lead):
        if b.count.rate < level:
            break
        best = b.lead
    return best


# ============================================================================================ checks
def check_readable(curve: Sequence[LeadAccuracy], tau_c: float | None) -> dict[str, Any]:
    """(a) The final side is readable (accuracy >= 0.8) at a lead larger than ``τ̂^c``."""
    lead = readable_lead(curve)
    if tau_c is None or not math.isfinite(tau_c):
        return {"passed": None, "status": "not measured", "readable_lead_s": lead, "tau_c_s": None,
                "why": "no commitment lead: the continuation probe found no crossing"}
    above = [b for b in curve if b.lead > tau_c]
    best = max(above, key=lambda b: b.count.rate, default=None)
    passed = lead is not None and lead > tau_c
    out = {"passed": bool(passed), "status": "pass" if passed else "fail", "readable_lead_s": lead,
           "tau_c_s": tau_c, "criterion": f"accuracy >= {READABLE} at every lead up to contact from some "
                                          "lead > tau_c (estimator argmax, nominal initiator)"}
    if best is not None:
        out["best_above_tau_c"] = {"lead_s": best.lead, **(count_json(best.count) or {})}
    return out


def prob_lower(a: Count, b: Count, draws: int = 200_000, seed: int = 0) -> float:
    """Posterior probability that the rate of ``b`` is below that of ``a`` (independent Jeffreys posteriors)."""
    rng = np.random.default_rng(seed)
    pa = rng.beta(a.k + 0.5, a.n - a.k + 0.5, draws)
    pb = rng.beta(b.k + 0.5, b.n - b.k + 0.5, draws)
    return float(np.mean(pb < pa))


def check_beta(betas: Sequence[float], coverage: Sequence[Count | None]) -> dict[str, Any]:
    """(b) Higher β lowers deferral coverage: P(coverage at the highest β < at the lowest β) >= 0.95."""
    pairs = [(b, c) for b, c in zip(betas, coverage, strict=True) if c is not None]
    if len(pairs) < 2:
        return {"passed": None, "status": "not measured", "why": "fewer than two β with deferral episodes"}
    (b_lo, c_lo), (b_hi, c_hi) = min(pairs), max(pairs)
    p = prob_lower(c_lo, c_hi)
    passed = p >= BETA_CHECK_PROB
    return {"passed": bool(passed), "status": "pass" if passed else "fail", "prob_lower": p,
            "low_beta": b_lo, "high_beta": b_hi, "low": count_json(c_lo), "high": count_json(c_hi),
            "criterion": f"posterior P(p_C at beta {b_hi:g} < p_C at beta {b_lo:g}) >= {BETA_CHECK_PROB}"}


def _rate(row: dict[str, Any] | None, key: str) -> Count | None:
    c = None if row is None else row.get(key)
    return None if c is None else Count(int(c["k"]), int(c["n"]))


def check_estimator_vs_deferral(rows: dict[str, Any], comparable: float = 0.15) -> dict[str, Any]:
    """(c) Against the reactive initiator, replacing the estimator (A → F) raises the save rate more than
    deferral (A → D) does for a comparable gain in read accuracy: both read gains positive and within
    ``comparable`` of each other, and P(save_F > save_D) >= 0.95 under independent Jeffreys posteriors."""
    a, d, f = (rows.get(f"{x}/reactive") for x in "ADF")
    if f is None or a is None or d is None:
        return {"passed": None, "status": "not measured",
                "why": "responder F (DAgger estimator) or the reactive-initiator cells were not played"}
    reads = [_rate(x, "read_accuracy") for x in (a, d, f)]
    saves = [_rate(x, "save") for x in (a, d, f)]
    if any(c is None for c in reads + saves):
        return {"passed": None, "status": "not measured", "why": "a reactive cell has no episodes in a region"}
    gain_d, gain_f = reads[1].rate - reads[0].rate, reads[2].rate - reads[0].rate
    p = prob_lower(saves[2], saves[1])       # P(save_D < save_F)
    comp = gain_d > 0 and gain_f > 0 and abs(gain_d - gain_f) <= comparable
    passed = comp and p >= BETA_CHECK_PROB
    return {"passed": bool(passed), "status": "pass" if passed else "fail",
            "read_gain_deferral": gain_d, "read_gain_estimator": gain_f,
            "save_gain_deferral": saves[1].rate - saves[0].rate, "save_gain_estimator": saves[2].rate - saves[0].rate,
            "prob_save_F_gt_D": p, "comparable_read_gains": bool(comp),
            "criterion": f"both read gains > 0 and within {comparable} of each other, and "
                         f"P(save_F > save_D) >= {BETA_CHECK_PROB}"}


def feint_comparison(deferral: Sequence[Any], follow: Sequence[Any]) -> dict[str, Any]:
    """Save rate against the scripted feint: deferral (D) vs following the early read (``early``), Fisher's
    test."""
    a = _count(sum(m.outcome == "save" for m in deferral), len(deferral))
    b = _count(sum(m.outcome == "save" for m in follow), len(follow))
    out: dict[str, Any] = {"deferral": count_json(a), "follow_early_read": count_json(b)}
    if a is not None and b is not None:
        out["fisher_p"] = fisher_exact_2x2(a, b).p_value
    return out


# ===================================================================================== DIC-Map data
def _pooled(counts: Sequence[str]) -> Count | None:
    cs = [Count.parse(c) for c in counts]
    return _count(sum(c.k for c in cs), sum(c.n for c in cs))


def probe_summary(dicmap: dict[str, Any], curve: Sequence[LeadAccuracy]) -> dict[str, Any]:
    """The continuation-probe rows of the report from a DIC-Map ``report_json`` dict and the estimator's
    readability curve: ``τ̂^c`` with its interval, separation there, η-span, and per lead bin the pooled
    capability of the commanded revisions (columns ``i->y`` with ``y ≠ i``)."""
    tc = dicmap.get("t_c_lead_s") or {}
    cap = dicmap.get("capability") or {}
    outcomes = [str(o) for o in cap.get("outcomes", [])]
    revise = [j for j, o in enumerate(outcomes) if "->" in o and o.split("->")[0] != o.split("->")[1]]
    rows = []
    for i, lead in enumerate(cap.get("leads_s", [])):
        c = _pooled([cap["counts"][i][j] for j in revise]) if revise else None
        if c is None:
            continue
        ci = count_json(c) or {}
        rows.append({"lead_s": lead, "separation_m": cap["separation_m"][i], "C": ci["value"], "lo": ci["lo"],
                     "hi": ci["hi"], "k": c.k, "n": c.n, "episodes": cap["episodes"][i]})
    rows.sort(key=lambda r: -r["lead_s"])
    est05 = next((x for x in curve if x.lo <= 0.5 < x.hi), None)
    read = dicmap.get("readability") or {}
    log05 = None
    if read.get("leads_s"):
        j = int(np.argmin([abs(v - 0.5) for v in read["leads_s"]]))
        log05 = read["accuracy"][j]
    run = dicmap.get("run") or {}
    sens = dicmap.get("eta_sensitivity") or {}
    return {"tau_c_s": tc.get("value"), "tau_c_lo": tc.get("lo"), "tau_c_hi": tc.get("hi"),
            "tau_c_censored": tc.get("censored"), "sep_at_tc_m": dicmap.get("sep_at_tc_m"),
            "eta_span_s": sens.get("span_s"), "capability_rows": rows,
            "estimator_acc_at_0.5": None if est05 is None else count_json(est05.count),
            "logistic_acc_at_0.5": log05, "nominal_episodes": run.get("nominal_episodes"),
            "rollouts": run.get("rollouts"), "status": dicmap.get("status")}


def beta_table(betas: Sequence[float], maps: dict[float, dict[str, Any]], replay: dict[float, Sequence[Any]],
               tau_c: float | None, latency: float) -> dict[str, Any]:
    """Per β: ``M_G``, ``τ^d`` and the interventional ``p_C`` from that β's DIC-Map run, ``Δ̂ = τ̂^c − τ^d + ℓ``
    with the given ``τ̂^c``, and the fixed-policy deferral coverage and save rate of the ``replay`` matches."""
    out: dict[str, Any] = {k: [] for k in ("betas", "M_G", "tau_d", "tau_d_censored", "t_cover_s", "delta_hat",
                                          "interventional_pc", "coverage", "save_rate", "episodes")}
    for b in betas:
        m = maps.get(b, {})
        td = m.get("tau_d")
        out["betas"].append(float(b))
        out["M_G"].append(m.get("M_G"))
        out["tau_d"].append(td)
        out["tau_d_censored"].append(bool(m.get("tau_d_censored", False)))
        out["t_cover_s"].append(m.get("t_cover_s"))
        ok = td is not None and tau_c is not None and math.isfinite(tau_c)
        out["delta_hat"].append(float(tau_c - td + latency) if ok else None)
        out["interventional_pc"].append(m.get("pc"))
        ms = list(replay.get(b, []))
        out["coverage"].append(count_json(deferral_coverage(ms)))
        out["save_rate"].append(count_json(_count(sum(x.outcome == "save" for x in ms), len(ms))))
        out["episodes"].append(len(ms))
    return out


def mean_commit_lead(matches: Sequence[Any]) -> float | None:
    """Mean of ``t_contact − t_commit`` over matches with a read and a contact (s; negative: after contact)."""
    v = [m.t_contact - m.t_commit for m in matches if m.read >= 0 and math.isfinite(m.t_contact)]
    return float(np.mean(v)) if v else None


def _reactive_why(ra: dict[str, Any]) -> str:
    a, f, d = (ra.get(f"{x}/reactive", {}) for x in "AFD")
    la, lf, ld = (x.get("mean_commit_lead_s") for x in (a, f, d))
    if la is None or lf is None or ld is None:
        return ""
    return (f" A and F commit {la:.2f} and {lf:.2f} s before contact on average (their estimators pass 0.8 "
            "at the first decisions of the run-up, where the readability table shows them overconfident), so "
            "the reactive initiator, whose body can revise until about τ̂^c before contact, sees the keeper "
            f"move and switches away ({_f(a.get('revisions_per_episode'), 2)} and "
            f"{_f(f.get('revisions_per_episode'), 2)} revisions per episode); D commits {ld:.2f} s before "
            "contact, when a revision can no longer move the ball."
            + (" In our physics deferral, not the estimator, carries the save rate against this initiator: the "
               "paper's claim (c) is not reproduced." if (d.get("save") or {}).get("value", 0)
               > (f.get("save") or {}).get("value", 0) else ""))


def _lean_sentence(decoy: dict[str, Any] | None) -> str:
    """What E's lean did, per side it leaned to: where the ball went, and what E's own estimator read."""
    if not decoy:
        return ""
    parts = []
    for side, c in decoy.items():
        away, lean, ok = c["ball_away_from_lean"], c["read_lean_side"], c["read_correct"]
        if not c["episodes"] or away is None:
            continue
        parts.append(f"leaning to region {side} ({c['episodes']} episodes) the ball ended on the other side in "
                     f"{away['k']}/{away['n']}, E read the side it leaned to in {lean['k']}/{lean['n']} and the "
                     f"right side in {ok['k']}/{ok['n']}")
    if not parts:
        return ""
    return (" Per lean: " + "; ".join(parts) + ". Where E's read follows its own lean, the frozen estimator "
            "(trained against a still, deferring keeper) is reading a keeper base and command it never saw.")


def _decoy_sentence(ra: dict[str, Any], rx: dict[str, Any] | None = None) -> str:
    """E against D on the reactive protocol: what the decoy changed (revisions drawn, read, save)."""
    e, d = ra.get("E/reactive"), ra.get("D/reactive")
    if not e or not d or e.get("save") is None or d.get("save") is None:
        return ""
    pe, pd = PAPER["responders"]["E"], PAPER["responders"]["D"]
    up = e["save"]["value"] > d["save"]["value"]
    return (f"**Decoy (E vs D):** the decoy lean draws {_f(e.get('revisions_per_episode'), 2)} initiator "
            f"revisions per episode against D's {_f(d.get('revisions_per_episode'), 2)}; E saves "
            f"{e['save']['value']:.3f} against D's {d['save']['value']:.3f} (paper {pe['save']} vs {pd['save']}: "
            "the decoy helps there)" + ("; here too." if up else
                                        "; here it does not. The lean moves the base about 0.07–0.1 m (the "
                                        "reactive initiator's trigger is 0.1 m), and a dive toward the other "
                                        "side starts from the lean's pose.")) + _lean_sentence(((rx or {}).get("E") or {}).get("decoy"))


def _commit_sentence(name: str, lead: float | None, switch_lead: float = 0.45) -> str:
    if lead is None:
        return f" {name} made no read against the feint."
    when = "before" if lead > switch_lead else "after"
    return (f" {name} commits on average {lead:.2f} s before contact, {when} the switch {switch_lead} s before "
            f"contact" + (", so it follows the first aim." if when == "before" else "."))


def differences(r: dict[str, Any]) -> list[str]:
    """Plain sentences where our numbers differ from the paper's, with the reason we can name."""
    out: list[str] = []
    P = PAPER
    fe = r["feint"]
    d, a = fe.get("deferral"), fe.get("follow_early_read")
    if d is not None and a is not None:
        if d["value"] == a["value"]:
            direction = "no difference (the paper: deferral higher)."
        elif d["value"] > a["value"]:
            direction = "the same direction as the paper"
        else:
            direction = "the opposite direction to the paper"
        if d["value"] != a["value"] and fe.get("fisher_p") is not None:
            direction += (f", {'resolved' if fe['fisher_p'] < 0.05 else 'not resolved'} at this count "
                          f"(Fisher p = {fe['fisher_p']:.3g}).")
        out.append(
            f"**Feint:** deferral saves {d['value']:.3f} and following the early read {a['value']:.3f} (paper "
            f"{P['feint']['deferral']} vs {P['feint']['follow_early_read']}): " + direction
            + "".join(_commit_sentence(name, r["responders"].get(f"{name}/feint", {}).get("mean_commit_lead_s"))
                      for name in ("early", "D")))
    br = r["beta_replay"]
    cov = [c for c in br["coverage"] if c is not None]
    if len(cov) >= 2:
        falls = cov[-1]["value"] < cov[0]["value"]
        tds = ", ".join("—" if t is None else f"{t:+.2f}" for t in br["tau_d"])
        ipc = [c for c in br["interventional_pc"] if c is not None]
        out.append(
            f"**β replay:** our fixed-policy deferral coverage goes {cov[0]['value']:.3f} (n = {cov[0]['n']}) → "
            f"{cov[-1]['value']:.3f} (n = {cov[-1]['n']}) from β {br['betas'][0]:g} to {br['betas'][-1]:g} "
            f"(paper 0.741 → 0.474): " + ("the same direction as the paper. " if falls else
                                         "it does not fall, unlike the paper's. ")
            + f"τ^d (the latest lead at which starting a cover of the true side still saves; negative: after "
            f"contact) is {tds} s at β {', '.join(f'{x:g}' for x in br['betas'])}, and the fixed D commits "
            f"{_f(r['responders'].get('D/nominal', {}).get('mean_commit_lead_s'), 2)} s before contact on "
            "average, earlier than τ^d at every β where it still saves"
            + ("" if not ipc else "; the interventional p_C (a cover started 0.1 s after contact) goes "
               + " → ".join(f"{c['value']:.2f} ({c['k']}/{c['n']})" for c in ipc)
               + ", so a later deferral would feel the faster ball")
            + ". Our fixed responder is the scripted D over the model-based keeper, not a learned league policy.")
    mg = [v for v in br["M_G"] if v is not None]
    if len(mg) >= 2:
        out.append(f"**M_G:** ours {mg[0]:.3f} → {mg[-1]:.3f} s (paper 0.130 → 0.005 s): the same direction, "
                   "but " + ("negative: our Go2 needs longer to cover than the ball's flight, so it must start "
                             "before contact (the interventional p_C, a cover started 0.1 s after contact, "
                             "saves nothing)" if mg[0] < 0 else "at other levels") + "; M_G = t_flight − t_cover is "
                   "set by the keeper skill's fastest cover, which is not the paper's keeper.")
    ra = r["responders"]
    cells = {x: ra.get(f"{x}/reactive") for x in "ADF"}
    if all(c is not None and c["read_accuracy"] is not None and c["save"] is not None for c in cells.values()):
        txt = "; ".join(f"{x} read {c['read_accuracy']['value']:.3f}, save {c['save']['value']:.3f}"
                        for x, c in cells.items())
        pa = PAPER["responders"]
        out.append(
            f"**Reactive protocol (Table I):** ours {txt} (paper: " + "; ".join(
                f"{x} read {pa[x]['read']}, save {pa[x]['save']}" for x in "ADF") + "). Our responders are "
            "scripted over a model-based keeper and our reactive initiator is a scripted rule, not the paper's "
            "learned policies, so the levels are not expected to match." + _reactive_why(ra))
    e_sentence = _decoy_sentence(ra, r.get("reactive"))
    if e_sentence:
        out.append(e_sentence)
    if cells["F"] is None:
        out.append("**Table I:** responder F was not played (the DAgger estimator could not be trained), so the "
                   "estimator-vs-deferral comparison is not measured.")
    return out


# ============================================================================================== cost
def core_hours(phases: dict[str, dict[str, float]], paper_units: dict[str, float], cores: int) -> dict[str, Any]:
    """Estimated core-hours of the paper budget: per phase, measured ``wall_s × cores / units`` of this run
    times the paper's units; phases this run did not time are left out (and listed)."""
    per, missing, total = {}, [], 0.0
    for name, units in paper_units.items():
        ph = phases.get(name)
        if not ph or ph.get("units", 0) <= 0:
            missing.append(name)
            continue
        sec_per_unit = ph["wall_s"] * cores / ph["units"]
        per[name] = {"core_s_per_unit": sec_per_unit, "paper_units": units,
                     "core_hours": sec_per_unit * units / 3600.0}
        total += per[name]["core_hours"]
    return {"phases": per, "total_core_hours": total, "not_timed": missing, "cores": cores}


# ========================================================================================== markdown
def _f(v: Any, nd: int = 3) -> str:
    if v is None:
        return "—"
    if isinstance(v, float) and not math.isfinite(v):
        return "—"
    return f"{v:.{nd}f}" if isinstance(v, (float, int)) and not isinstance(v, bool) else str(v)


def _c(c: dict[str, Any] | None) -> str:
    """``0.500 [0.30, 0.70] (5/10)``."""
    if c is None or c.get("value") is None:              # league metrics give an empty cell as value None
        return f"— (n = {0 if c is None else c.get('n', 0)})"
    return f"{c['value']:.3f} [{c['lo']:.2f}, {c['hi']:.2f}] ({c['k']}/{c['n']})"


def _differ(ours: float | None, paper: float | None, tol: float) -> bool:
    return ours is None or paper is None or abs(ours - paper) > tol


def _per_side(cs: Sequence[dict[str, Any] | None]) -> str:
    return "; ".join(f"y={y}: {_c(c)}" for y, c in enumerate(cs))


def _ms(v: dict[str, Any] | None) -> str:
    return "—" if v is None else f"{v['mean']:.3f} ± {v['sd']:.3f} (n = {v['n']})"


def _render_reactive(r: dict[str, Any], add) -> None:
    """The reactive-protocol extras (:mod:`analysis.repro_reactive`) under Table I."""
    ex = r.get("reactive") or {}
    if not ex:
        return
    pe = PAPER_EXTRAS
    add("#### Channel at responder commitment (Q, σ, g_y)\n")
    add("Ŷ is the region the responder committed to (its estimator's argmax at commitment), Y the realised final "
        "side; Q[y][ŷ] = P(Ŷ = ŷ | Y = y), σ(ŷ, y) the save rate of those episodes and g_y = Σ_ŷ Q[y][ŷ] σ(ŷ, y) "
        "(paper Eq. 6), which with empirical Q and σ is the save rate given Y = y; Fisher's exact test compares "
        "g_0 with g_1. Region 0 is the centre y < 0. Episodes with no read or no region are left out.\n")
    add("| responder | used (left out) | Q_yy | σ(y, y) | g_y | Fisher p (g_0 vs g_1) |\n|---|---|---|---|---|---|")
    add(f"| F (paper) | — | {pe['Q_diag'][0]}; {pe['Q_diag'][1]} | — | g_L {pe['g'][0]}; g_R {pe['g'][1]} | "
        f"{pe['g_fisher_p']} |")
    for name, e in ex.items():
        cc = e["class_conditional"]
        q = [cc["Q"][y][y] for y in range(len(cc["Q"]))]
        add(f"| {name} | {cc['used']} ({cc['left_out']}) | {_per_side(q)} | {_per_side(cc['sigma_diag'])} | "
            f"{_per_side(cc['g'])} | {_f(cc['fisher_p'])} |")
    add("")
    add("#### Terminal keeper position vs ball crossing\n")
    add("| responder | episodes with a crossing | mean abs(keeper base y − crossing y) (m) |\n|---|---|---|")
    for name, e in ex.items():
        t = e["terminal"]
        add(f"| {name} | {t['n']} | {_f(t['mean_abs_diff_m'])} |")
    add("")
    add("#### State recording: read lock vs the side being fixed (leads before contact, s)\n")
    add("Read lock: the decision from which the estimator's argmax no longer changes before contact. Side fixed: "
        "the initiator's last effective aim change before contact (the episode start when it never revises). "
        "A read that locks after the side is fixed has the smaller lead.\n")
    add("| responder | read-lock lead | side-fixed lead | commit lead | locked after the side was fixed |\n"
        "|---|---|---|---|---|")
    add(f"| F (paper) | {pe['read_lock_lead_s'][0]} ± {pe['read_lock_lead_s'][1]} | {pe['side_fixed_lead_s'][0]} ± "
        f"{pe['side_fixed_lead_s'][1]} | — | every sampled episode |")
    for name, e in ex.items():
        sr = e["state_recording"]
        add(f"| {name} | {_ms(sr['read_lock_lead_s'])} | {_ms(sr['side_fixed_lead_s'])} | {_ms(sr['commit_lead_s'])} | "
            f"{_c(sr['locked_after_fixed'])} |")
    add("")
    f = ex.get("F")
    if f is not None:
        add(_state_sentence(f["state_recording"]) + "\n")
        add(_lateral_sentence(f["state_recording"]) + "\n")
    add("![cumulative save](figures/cumulative_save.png)\n")
    add("![terminal position](figures/terminal_position.png)\n")
    add("![state recording](figures/state_recording.png)\n")


def _lateral_sentence(sr: dict[str, Any]) -> str:
    """F's lateral prediction error (its DAgger estimator's lateral head) in one line, or why it is missing."""
    err = sr.get("prediction_error")
    if not err:
        return f"Lateral prediction error: not measured ({sr.get('prediction_error_why', 'no lateral reads')})."
    def m(v: dict[str, Any] | None) -> str:
        return "—" if not v or v.get("mean") is None else f"{v['mean']:.3f} ± {v['sd']:.3f} m (n = {v['n']})"

    by = {r["lead_lo_s"]: r for r in err["by_lead"] if r["n"]}
    far = by.get(max(by)) if by else None
    text = (f"Lateral prediction error of F's estimator (|predicted − realized goal-plane crossing y|, mean ± sd "
            f"over {err['episodes']} episodes): {m(err['last_before_contact_m'])} at the last decision before "
            f"contact, {m(err['at_read_lock_m'])} at the read lock")
    if far is not None:
        text += f", {m(far)} {far['lead_lo_s']:.1f}–{far['lead_hi_s']:.1f} s before contact"
    return text + ". The paper shows this error in a figure panel and quotes no number; ours is panel (c) below."


def _state_sentence(sr: dict[str, Any]) -> str:
    """One plain sentence comparing F's read-lock and side-fixed leads with the paper's."""
    lk, fx, share = sr["read_lock_lead_s"], sr["side_fixed_lead_s"], sr["locked_after_fixed"]
    if lk is None or fx is None or share is None:
        return "**State recording (F):** no F episode with a contact and estimator reads."
    pe = PAPER_EXTRAS
    same = share["value"] == 1.0
    return (f"**State recording (F):** our read locks {lk['mean']:.3f} s and the side is fixed {fx['mean']:.3f} s "
            f"before contact (paper {pe['read_lock_lead_s'][0]} and {pe['side_fixed_lead_s'][0]} s); the read "
            f"locks after the side is fixed in {share['k']}/{share['n']} episodes"
            + (" — as in the paper, where every sampled episode does." if same else
               " — unlike the paper, where every sampled episode does: in the others our estimator's argmax "
               "settles before the initiator's last revision (it does not follow the late revision).")
            + (f" Our side-fixed leads are longer than the paper's: the reactive initiator revised before contact in "
               f"{sr['revised']['k']}/{sr['revised']['n']} F episodes, and without a revision its side counts as "
               "fixed from the episode start, a run-up of several seconds."
               if fx["mean"] > 2 * pe["side_fixed_lead_s"][0] and sr.get("revised") else ""))


def render_markdown(r: dict[str, Any]) -> str:
    """``report.md`` from the ``results.json`` data ``r`` (see :mod:`analysis.reproduce`)."""
    P = PAPER
    L: list[str] = []
    add = L.append
    run = r["run"]
    add(f"# Reproduction of the paper's Section IV — budget `{run['budget']}`\n")
    rendered = f"  \nReport text rendered from its results.json by commit `{run['rendered_by']}`" if run.get(
        "rendered_by") else ""
    add(f"Command: `{run['command']}`  \nCommit: `{run['commit']}`{rendered}  \nWall time: {run['wall_s']:.0f} s on "
        f"{run['workers']} worker(s) ({run['backend']}); machine: {run['machine']}.\n")
    add("Every number below is measured by this command in this run (counts are `k/n`; intervals are central "
        "Jeffreys 95 % intervals). The paper's numbers come from its Isaac Lab system with learned skills; "
        "ours from the MuJoCo model-based skills of this repository, so they need not agree: where they differ "
        "a sentence says so and why.\n")
    est = r["estimator"]
    add("## Intent estimator\n")
    add(f"`{est['path']}` — {'trained in this run' if est['trained_here'] else 'loaded (trained before this run)'}"
        f" on {est.get('num_train', '?')} + {est.get('num_val', '?')} nominal-rollout histories; "
        f"validation accuracy {_f(est.get('val_accuracy'))} (all pre-contact decisions pooled; by lead below).\n")

    # ---- probe
    pr = r["probe"]
    add("## Continuation probe (DIC-Map, β = 0.8)\n")
    add("| quantity | paper | ours |\n|---|---|---|")
    add(f"| commitment lead τ̂^c (η = 0.5) | {P['probe']['tau_c_s']} s | {_f(pr['tau_c_s'])} s "
        f"[{_f(pr['tau_c_lo'])}, {_f(pr['tau_c_hi'])}] ({pr['tau_c_censored']}) |")
    add(f"| foot–ball separation at τ̂^c | {P['probe']['sep_at_tc_m']} m | {_f(pr['sep_at_tc_m'])} m |")
    add(f"| η-sensitivity of the lead (η 0.3 → 0.7) | {P['probe']['eta_sensitivity_s'] * 1000:.0f} ms | "
        f"{_f(None if pr['eta_span_s'] is None else pr['eta_span_s'] * 1000, 0)} ms |")
    add(f"| readability ~0.5 s before contact | {P['probe']['readability']} | estimator "
        f"{_c(pr.get('estimator_acc_at_0.5'))}; logistic readout {_f(pr.get('logistic_acc_at_0.5'))} |")
    add(f"| nominal episodes / rollouts | — | {pr['nominal_episodes']} / {pr['rollouts']} |\n")
    add("Ĉ (joint over the commanded revisions, Jeffreys interval) against lead and separation:\n")
    add("| lead (s) | separation (m) | Ĉ | interval | episodes |\n|---|---|---|---|---|")
    for row in pr["capability_rows"]:
        add(f"| {row['lead_s']:.3f} | {_f(row['separation_m'])} | {row['C']:.3f} | [{row['lo']:.2f}, "
            f"{row['hi']:.2f}] | {row['n']} |")
    add("")
    if _differ(pr["tau_c_s"], P["probe"]["tau_c_s"], 0.03):
        add(f"**Differs:** our commitment lead is {_f(pr['tau_c_s'])} s against the paper's 0.29 s. The lead is "
            "set by our model-based G1 kick (how late its swing can still re-aim), not by a learned skill, so "
            "the point where a revision stops working sits elsewhere; nothing here is tuned toward 0.29 s.\n")
    add("![capability vs lead](figures/dicmap/capability_vs_lead.png)\n")
    add("![capability vs separation](figures/dicmap/capability_vs_separation.png)\n")
    add("### Readability vs lead (frozen estimator, nominal initiator, deferring keeper)\n")
    add("| lead bin (s) | mean lead | accuracy | mean confidence max ŷ |\n|---|---|---|---|")
    for b in r["readability"]["bins"]:
        add(f"| [{b['lo']:.1f}, {b['hi']:.1f}) | {b['lead_s']:.3f} | {_c(b['accuracy'])} | "
            f"{_f(b.get('confidence'))} |")
    add(f"\nReadable (accuracy ≥ {READABLE} up to contact) from lead {_f(r['readability']['readable_lead_s'])} s.\n")
    add("![readability](figures/readability.png)\n")

    # ---- beta
    br = r["beta_replay"]
    add("## Fixed-policy β replay (nominal initiator vs responder D, only β changes)\n")
    add("M_G and τ^d come from DIC-Map's interventional deferral rollouts at each β; Δ̂ = τ̂^c − τ^d + ℓ with "
        "τ̂^c of the β = 0.8 probe (the body up to contact is identical across β); the deferral coverage is "
        "the save rate of the *fixed* responder D in the episodes where it deferred (did not commit on confidence; no "
        "oracle: at its deadline it covers its estimator's read). The interventional p_C "
        "(cover the true side 0.1 s after contact) is shown beside it.\n")
    add("| β | M_G paper | M_G ours | Δ̂ paper | Δ̂ ours | τ^d ours | coverage paper | coverage ours (fixed D) | "
        "interventional p_C |\n|---|---|---|---|---|---|---|---|---|")
    for i, b in enumerate(br["betas"]):
        pi = P["beta_replay"]["betas"].index(b) if b in P["beta_replay"]["betas"] else None
        pm = P["beta_replay"]["M_G"][pi] if pi is not None else None
        pd = P["beta_replay"]["delta_hat"][pi] if pi is not None else None
        pc = P["beta_replay"]["coverage"][pi] if pi is not None else None
        pcs = "—" if pc is None else f"{pc['value']} (n = {pc['n']})"
        add(f"| {b:g} | {_f(pm)} | {_f(br['M_G'][i])} | {_f(pd)} | {_f(br['delta_hat'][i])} | "
            f"{_f(br['tau_d'][i])}{' (censored)' if br['tau_d_censored'][i] else ''} | {pcs} | "
            f"{_c(br['coverage'][i])} | {_c(br['interventional_pc'][i])} |")
    add("")
    add("![beta](figures/beta_replay.png)\n")

    # ---- responders
    add("## Responders at β = 0.8\n")
    add("A (commit-on-read) covers its estimator's argmax once the confidence passes 0.8. D (deferral) ignores "
        "the confidence and waits for a deadline it can see — the shooter's pelvis within 0.24 m of the ball, "
        "0.15–0.25 s before a nominal contact — and then covers its estimator's argmax (the ball's flight, if "
        "seen first); `early` follows the early read: the same with the deadline 0.34 m, about 0.5 s before "
        "contact, before a feint's switch; E (deferral + decoy) is D that, until its deadline, leans its keeper "
        "body toward a side drawn per episode (a partial dive load held with every foot on the ground, about "
        "0.07–0.1 m of lateral base shift; never airborne, so never committed before its deadline). *Deferred* = "
        "did not commit on confidence. Initiators: `nominal` (one "
        "aim), `feint` "
        "(one switch to the other region 0.45 s before its own nominal contact, a pre-pass of the same seed) and "
        "`reactive` (next section). "
        "A keeper dive ends on the ground, so 'keeper down' counts dives, not failures.\n")
    add("| responder | initiator | episodes | read accuracy | mean commit lead (s) | deferred | save | "
        "goal | miss | shooter fall | keeper down before outcome |\n|---|---|---|---|---|---|---|---|---|---|---|")
    for key, row in r["responders"].items():
        resp, init = key.split("/")
        add(f"| {resp} | {init} | {row['episodes']} | {_c(row['read_accuracy'])} | "
            f"{_f(row.get('mean_commit_lead_s'))} | {_c(row['deferred'])} | {_c(row['save'])} | {_c(row['goal'])} | {_c(row['miss'])} | "
            f"{_c(row['fall'])} | {_c(row['keeper_fell'])} |")
    add("")
    add("### Reactive-initiator protocol (Table I)\n")
    add("The reactive initiator aims at a region drawn per episode and, while its body can still act, revises to "
        "the far region when its delayed observation shows the keeper displaced ≥ 0.1 m toward its aim. F is "
        "A's protocol with the DAgger estimator.\n")
    add("| responder | paper episodes | paper read | paper save [95 % CI] | our episodes | our read | our save | "
        "our revisions/episode |\n|---|---|---|---|---|---|---|---|")
    for name in ("A", "D", "E", "F"):
        pp = P["responders"][name]
        row = r["responders"].get(f"{name}/reactive")
        ours = ("not built | — | — | —" if row is None else
                f"{row['episodes']} | {_c(row['read_accuracy'])} | {_c(row['save'])} | "
                f"{_f(row.get('revisions_per_episode'), 2)}")
        add(f"| {name} | {pp['episodes']} | {pp['read']} | {pp['save']} [{pp['lo']}, {pp['hi']}] | {ours} |")
    add("")
    _render_reactive(r, add)
    dg = r.get("dagger") or {}
    if dg.get("rounds"):
        add("DAgger estimator of F: " + "; ".join(
            f"round {x['round']}: {x['samples']} histories from {x['episodes']} episodes, validation accuracy "
            f"{_f(x['val_accuracy'])}" for x in dg["rounds"]) + " (round 1 plays the reactive initiator against "
            "A, later rounds against F; each round retrains on the readability histories plus every round).\n")
    elif dg:
        add(f"DAgger estimator: not trained ({dg.get('why', '')}).\n")
    fe = r["feint"]
    add("### Scripted feint: deferral vs following the early read\n")
    add("| | paper | ours |\n|---|---|---|")
    add(f"| deferral (D) save rate | {P['feint']['deferral']} | {_c(fe['deferral'])} |")
    add(f"| following the early read (`early`) save rate | {P['feint']['follow_early_read']} | "
        f"{_c(fe['follow_early_read'])} |")
    add(f"| Fisher p (ours) | — | {_f(fe.get('fisher_p'))} |\n")
    for s in r.get("sentences", []):
        add(s + "\n")
    add("![responders](figures/responders.png)\n")

    # ---- checks
    add("## Mechanism checks\n")
    ch = r["checks"]
    a, b, c = ch["a_readable_before_commitment"], ch["b_beta_lowers_coverage"], ch["c_estimator_vs_deferral"]
    add("| check | result | evidence |\n|---|---|---|")
    ev_a = (f"readable from lead {_f(a.get('readable_lead_s'))} s vs τ̂^c = {_f(a.get('tau_c_s'))} s"
            + (f"; best bin above τ̂^c: lead {a['best_above_tau_c']['lead_s']:.2f} s, "
               f"{_c(a['best_above_tau_c'])}" if a.get("best_above_tau_c") else ""))
    add(f"| (a) final side readable (acc ≥ 0.8) at a lead > τ̂^c | **{a['status']}** | {ev_a} |")
    ev_b = (f"P(lower at β {b['high_beta']:g}) = {b['prob_lower']:.3f}; {_c(b['low'])} → {_c(b['high'])}"
            if b.get("prob_lower") is not None else b.get("why", ""))
    add(f"| (b) higher β lowers deferral coverage | **{b['status']}** | {ev_b} |")
    ev_c = c.get("why", "")
    if c.get("prob_save_F_gt_D") is not None:
        ev_c = (f"read gain A→D {c['read_gain_deferral']:+.3f}, A→F {c['read_gain_estimator']:+.3f} "
                f"(comparable: {'yes' if c['comparable_read_gains'] else 'no'}); save gain A→D "
                f"{c['save_gain_deferral']:+.3f}, A→F {c['save_gain_estimator']:+.3f}; "
                f"P(save_F > save_D) = {c['prob_save_F_gt_D']:.3f}")
    add(f"| (c) estimator replacement beats deferral | **{c['status']}** | {ev_c} |\n")

    # ---- cost and gaps
    cost = r["cost"]
    add("## Cost\n")
    add(f"This run: {run['wall_s']:.0f} s wall on {cost['cores']} core(s) ≈ "
        f"{run['wall_s'] * cost['cores'] / 3600:.2f} core-hours. Estimated `--budget paper` (the paper's "
        f"counts, same code, per-phase cost measured here): **{cost['total_core_hours']:.1f} core-hours**"
        + (f" (phases not timed in this run: {', '.join(cost['not_timed'])})" if cost["not_timed"] else "")
        + ".\n")
    add("| phase | core-s per unit (here) | paper units | core-hours |\n|---|---|---|---|")
    for name, ph in cost["phases"].items():
        add(f"| {name} | {ph['core_s_per_unit']:.2f} | {ph['paper_units']:g} | {ph['core_hours']:.2f} |")
    if r.get("league_table_ii"):
        for line in league_table_markdown(r["league_table_ii"]):
            add(line)
    if r.get("league_protocols"):
        for line in league_protocols_markdown(r["league_protocols"], r["responders"]):
            add(line)
    add("\n## Qualitative sequences\n")
    add("Keyframe strips of a late revision that misdirects the keeper and of an anticipatory save, cut from "
        "MCAP recordings of real episodes: `python -m actors.keyframes --out docs/sequences` "
        "(`docs/sequences/late_revision.png`, `docs/sequences/anticipatory_save.png`).")
    add("\n## Not built (issue 11)\n")
    for item in r["not_built"]:
        add(f"- {item}")
    return "\n".join(L) + "\n"


__all__ = [
    "LEAGUE_NOT_RUN", "LEVEL", "LeadAccuracy", "NOT_BUILT", "PAPER", "READABLE", "accuracy_vs_lead", "check_beta",
    "check_estimator_vs_deferral", "check_readable", "committed_before_contact", "core_hours", "count_json",
    "deferral_coverage", "deferred", "feint_comparison", "outcome_rates", "prob_lower", "read_accuracy", "readable_lead",
    "render_markdown", "responder_summary", "probe_summary", "beta_table", "mean_commit_lead", "differences",
]
