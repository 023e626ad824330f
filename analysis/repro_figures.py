"""PNG figures of the reproduction report, drawn from the ``results.json`` data (matplotlib, Agg backend).

* ``readability.png`` — the frozen estimator's accuracy vs lead with Jeffreys intervals, τ̂^c and 0.8;
* ``beta_replay.png`` — (a) M_G and Δ̂ vs β, (b) fixed-policy deferral coverage vs β and (c) vs M_G (where
  M_G is defined) with Jeffreys intervals and cell counts (paper, Fig. 7), the paper's points beside ours;
* ``responders.png`` — save rates of A and D against the nominal and feint initiators, with intervals;
* ``cumulative_save.png`` — running save rate vs episode index per reactive-protocol responder (paper Fig. 5 (b));
* ``terminal_position.png`` — keeper base's terminal y against the ball's crossing y (paper Fig. 5 (d));
* ``state_recording.png`` — responder F: (a) ball paths by terminal event, (b) read-lock lead against
  side-fixed lead, (c) the estimator's lateral prediction error vs lead, where it has a lateral head (paper
  Fig. 8 (a), (b), (d)).

The DIC-Map figures of the β = 0.8 probe (capability vs lead and vs separation, ...) are written by
:func:`analysis.dicmap_figures.write_figures` into ``figures/dicmap/``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from analysis.repro_reactive import PAPER_EXTRAS
from analysis.repro_report import PAPER, READABLE


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _err(cs: list[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
    v = np.array([c["value"] for c in cs])
    return v, np.clip(np.vstack([v - [c["lo"] for c in cs], np.array([c["hi"] for c in cs]) - v]), 0, None)


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _readability(r: dict[str, Any], out: Path) -> Path | None:
    bins = [b for b in r["readability"]["bins"] if b["accuracy"] is not None]
    if not bins:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    v, e = _err([b["accuracy"] for b in bins])
    ax.errorbar([b["lead_s"] for b in bins], v, yerr=e, marker="o", capsize=3, label="estimator argmax ŷ")
    ax.axhline(READABLE, color="grey", ls="--", lw=1, label=f"accuracy {READABLE}")
    ax.axhline(0.5, color="grey", ls=":", lw=1, label="chance (K = 2)")
    tc = r["probe"].get("tau_c_s")
    if tc is not None:
        ax.axvline(tc, color="k", lw=1, label=f"τ̂^c = {tc:.2f} s")
    ax.axvline(PAPER["probe"]["tau_c_s"], color="tab:red", lw=1, ls="-.", label="paper τ̂^c = 0.29 s")
    ax.set_xlabel("lead before contact (s)")
    ax.set_ylabel("accuracy of the final side")
    ax.set_ylim(-0.03, 1.03)
    ax.invert_xaxis()
    ax.legend(fontsize=7)
    ax.set_title(f"readability ({r['readability']['episodes']} nominal episodes)")
    return _save(fig, out / "readability.png")


def _beta(r: dict[str, Any], out: Path) -> Path | None:
    br = r["beta_replay"]
    if not br["betas"]:
        return None
    plt = _plt()
    fig, (a, mid, b) = plt.subplots(1, 3, figsize=(14, 3.9))
    betas = np.array(br["betas"])
    for key, label, m in (("M_G", "M_G ours", "o-"), ("delta_hat", "Δ̂ ours", "s-")):
        vals = np.array([np.nan if v is None else v for v in br[key]], float)
        a.plot(betas, vals, m, label=label)
    pb = PAPER["beta_replay"]
    a.plot(pb["betas"], [np.nan if v is None else v for v in pb["M_G"]], "o", mfc="none", color="tab:blue",
           label="M_G paper")
    a.plot(pb["betas"], pb["delta_hat"], "s", mfc="none", color="tab:orange", label="Δ̂ paper")
    a.axhline(0, color="grey", lw=0.8)
    a.set_xlabel("β (launch-speed scale)")
    a.set_ylabel("margin (s)")
    a.set_title("(a) spare-time and no-reaction margins")
    a.legend(fontsize=7)
    cov = [(beta, cc) for beta, cc in zip(br["betas"], br["coverage"], strict=True) if cc is not None]
    if cov:
        v, e = _err([cc for _, cc in cov])
        mid.errorbar([x for x, _ in cov], v, yerr=e, marker="o", capsize=3, label="ours (fixed D)")
        for x, cc in cov:
            mid.annotate(f"{cc['k']}/{cc['n']}", (x, cc["value"]), textcoords="offset points", xytext=(5, 5),
                       fontsize=7)
    pcv = [(x, cc) for x, cc in zip(pb["betas"], pb["coverage"], strict=True) if cc is not None]
    mid.plot([x for x, _ in pcv], [cc["value"] for _, cc in pcv], "o", mfc="none", color="tab:red", label="paper")
    mid.set_xlabel("β (launch-speed scale)")
    mid.set_ylabel("deferral coverage")
    mid.set_ylim(-0.03, 1.03)
    mid.set_title("(b) deferral coverage vs β")
    mid.legend(fontsize=7)
    pts = [(mg, c, beta) for mg, c, beta in zip(br["M_G"], br["coverage"], br["betas"], strict=True)
           if mg is not None and c is not None]
    if pts:
        v, e = _err([c for _, c, _ in pts])
        b.errorbar([p[0] for p in pts], v, yerr=e, marker="o", capsize=3, ls="-", label="ours (fixed D)")
        for mg, c, beta in pts:
            b.annotate(f"β {beta:g}\n{c['k']}/{c['n']}", (mg, c["value"]), textcoords="offset points",
                       xytext=(5, -18), fontsize=7)
    pm = [(m, c) for m, c in zip(pb["M_G"], pb["coverage"], strict=True) if m is not None and c is not None]
    b.plot([m for m, _ in pm], [c["value"] for _, c in pm], "o", mfc="none", color="tab:red", label="paper")
    b.set_xlabel("responder spare-time margin M_G (s)")
    b.set_ylabel("deferral coverage")
    b.set_ylim(-0.03, 1.03)
    b.set_title("(c) coverage vs M_G (Jeffreys 95 %)")
    b.legend(fontsize=7)
    return _save(fig, out / "beta_replay.png")


def _responders(r: dict[str, Any], out: Path) -> Path | None:
    rows = [(k, v["save"]) for k, v in r["responders"].items() if v["save"] is not None]
    if not rows:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    v, e = _err([c for _, c in rows])
    x = np.arange(len(rows))
    colors = {**_COLORS, "early": "tab:orange"}
    ax.bar(x, v, yerr=e, capsize=4, color=[colors.get(k.split("/")[0], "tab:gray") for k, _ in rows])
    for i, (_, c) in enumerate(rows):
        ax.text(i, min(c["hi"] + 0.02, 0.97), f"{c['k']}/{c['n']}", ha="center", fontsize=8)
    fe = PAPER["feint"]
    keys = [k for k, _ in rows]
    for key, val in (("early/feint", fe["follow_early_read"]), ("D/feint", fe["deferral"])):
        if key in keys:
            ax.plot(keys.index(key), val, "r_", ms=20, mew=2, label="paper (feint)" if key == "D/feint" else None)
    for name in ("A", "D", "E", "F"):
        key = f"{name}/reactive"
        if key in keys:
            ax.plot(keys.index(key), PAPER["responders"][name]["save"], "m_", ms=20, mew=2,
                    label="paper (Table I, reactive)" if name == "A" else None)
    ax.set_xticks(x, keys, rotation=30, ha="right")
    ax.set_ylabel("save rate")
    ax.set_ylim(0, 1.05)
    ax.set_title("responders at β = 0.8 (Jeffreys 95 %)")
    ax.legend(fontsize=7)
    return _save(fig, out / "responders.png")


_COLORS = {"A": "tab:blue", "D": "tab:green", "E": "tab:brown", "F": "tab:purple"}
_EVENTS = {"save": "tab:green", "goal": "tab:red", "miss": "tab:gray", "fall": "k", "timeout": "tab:orange"}


def _cumulative(r: dict[str, Any], out: Path) -> Path | None:
    ex = {k: v for k, v in (r.get("reactive") or {}).items() if v["cumulative_save"]}
    if not ex:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 3.8))
    for name, e in ex.items():
        c = e["cumulative_save"]
        color = _COLORS.get(name, "tab:gray")
        ax.plot(np.arange(1, len(c) + 1), c, color=color, marker="o" if len(c) < 20 else None,
                label=f"{name} ours (n = {len(c)})")
        ax.axhline(PAPER["responders"][name]["save"], color=color, ls=":", lw=1)
    ax.set_xlabel("episode")
    ax.set_ylabel("cumulative save rate")
    ax.set_ylim(-0.03, 1.03)
    ax.set_title("reactive protocol, β = 0.8 (dotted: paper's final rate)")
    ax.legend(fontsize=7)
    return _save(fig, out / "cumulative_save.png")


def _terminal(r: dict[str, Any], out: Path) -> Path | None:
    ex = {k: v["terminal"] for k, v in (r.get("reactive") or {}).items() if v["terminal"]["n"]}
    if not ex:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 4.5))
    for name, t in ex.items():
        p = np.array([x[:2] for x in t["points"]], float)
        ax.scatter(p[:, 0], p[:, 1], s=14, alpha=0.7, color=_COLORS.get(name, "tab:gray"),
                   label=f"{name}: mean |Δy| {t['mean_abs_diff_m']:.2f} m (n = {t['n']})")
    lim = [-1.6, 1.6]
    ax.plot(lim, lim, color="grey", lw=0.8, ls="--")
    ax.set_xlabel("ball crossing y (m)")
    ax.set_ylabel("keeper base y at the end (m)")
    ax.set_title("terminal keeper position vs crossing (reactive)")
    ax.legend(fontsize=7)
    return _save(fig, out / "terminal_position.png")


def _state(r: dict[str, Any], out: Path) -> Path | None:
    f = (r.get("reactive") or {}).get("F")
    if f is None:
        return None
    sr = f["state_recording"]
    plt = _plt()
    err = sr.get("prediction_error")
    fig, axes = plt.subplots(1, 3 if err else 2, figsize=(16 if err else 11, 4))
    a, b = axes[0], axes[1]
    for event, paths in sr["ball_paths"].items():
        for i, p in enumerate(paths):
            p = np.array(p, float)
            a.plot(p[:, 0], p[:, 1], color=_EVENTS.get(event, "tab:gray"), lw=0.8, alpha=0.6,
                   label=f"{event} ({len(paths)})" if i == 0 else None)
    a.set_xlabel("ball x (m)")
    a.set_ylabel("ball y (m)")
    a.set_title("(a) F: ball paths by terminal event")
    a.legend(fontsize=7)
    pts = np.array([(e["side_fixed_lead_s"], e["read_lock_lead_s"]) for e in sr["episodes"]
                    if e["side_fixed_lead_s"] is not None and e["read_lock_lead_s"] is not None], float)
    pts = pts[np.all(np.isfinite(pts), axis=1)] if len(pts) else pts
    if len(pts):
        b.scatter(pts[:, 0], pts[:, 1], s=16, color="tab:purple", label=f"ours (n = {len(pts)})")
        hi = float(np.max(pts)) * 1.05 + 0.05
        b.plot([0, hi], [0, hi], color="grey", lw=0.8, ls="--", label="lock = side fixed")
    pe = PAPER_EXTRAS
    b.errorbar([pe["side_fixed_lead_s"][0]], [pe["read_lock_lead_s"][0]], xerr=[pe["side_fixed_lead_s"][1]],
               yerr=[pe["read_lock_lead_s"][1]], fmt="o", mfc="none", color="tab:red", label="paper (mean ± sd)")
    b.set_xlabel("side-fixed lead before contact (s)")
    b.set_ylabel("read-lock lead before contact (s)")
    b.set_title("(b) F: below the diagonal, the read\nlocks after the side is fixed", fontsize=10)
    b.legend(fontsize=7)
    if err:
        c = axes[2]
        rows = [r for r in err["by_lead"] if r["n"]]
        mid = [0.5 * (r["lead_lo_s"] + r["lead_hi_s"]) for r in rows]
        c.errorbar(mid, [r["mean"] for r in rows], yerr=[r["sd"] for r in rows], fmt="o-", color="tab:purple",
                   capsize=3, label=f"mean ± sd ({err['episodes']} episodes)")
        c.invert_xaxis()
        c.set_xlabel("lead before contact (s)")
        c.set_ylabel("|predicted − realized crossing y| (m)")
        c.set_title("(c) F: lateral prediction error", fontsize=10)
        c.set_ylim(bottom=0)
        c.legend(fontsize=7)
    return _save(fig, out / "state_recording.png")


def write_figures(r: dict[str, Any], out: Path) -> list[Path]:
    """Write the report's own figures into ``out``; returns the paths (DIC-Map's included if present)."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [p for p in (_readability(r, out), _beta(r, out), _responders(r, out), _cumulative(r, out),
                         _terminal(r, out), _state(r, out)) if p is not None]
    dic = out / "dicmap"
    if dic.is_dir():
        paths += sorted(dic.glob("*.png"))
    return paths


__all__ = ["write_figures"]
