"""PNG figures of a DIC-Map run (matplotlib, Agg backend).

* ``capability_vs_lead.png`` / ``capability_vs_separation.png`` — ``Ĉ_t(y)`` per alternative with 95 %
  Jeffreys intervals, η, and the commitment lead / separation (paper, Fig. 3b);
* ``readability_vs_lead.png`` — held-out read accuracy with Jeffreys intervals and chance (Fig. 3c);
* ``deferral_vs_lead.png`` — save rate of a deferring keeper that covers at each lead, with ``τ^d``;
* ``posterior_panels.png`` — (a) coverage posteriors, (b) posterior CDF of ``r``, (c) ceiling posterior
  against the observed ``m``, (d) posterior CDF of the deviation gain (Fig. 6); only when certified.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from analysis.dicmap import DicMapResult, PosteriorDraws, TimingAnalysis

__all__ = ["write_figures"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _yerr(est: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Error-bar lengths; a Jeffreys interval need not contain k/n at k = 0 or n, so clip at zero."""
    return np.clip(np.vstack([est - lo, hi - est]), 0.0, None)


def _capability(ax: Axes, x: np.ndarray, timing: TimingAnalysis, eta: float, xlabel: str,
                lines: bool = True) -> None:
    tab = timing.table
    for j, y in enumerate(tab.outcomes):
        est, lo, hi = tab.estimate[:, j], tab.lo[:, j], tab.hi[:, j]
        nominal, target = str(y).split("->")
        kind = "keep" if nominal == target else "revise"
        style = ("-" if kind == "revise" else ":") if lines else "none"
        ax.errorbar(x, est, yerr=_yerr(est, lo, hi), marker="o", capsize=3, ls=style,
                    label=f"{kind}: nominal {nominal} → y = {target}")
    ax.axhline(eta, color="grey", ls="--", lw=1, label=f"η = {eta:g}")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("capability Ĉ_t(y)")
    ax.set_ylim(-0.03, 1.03)
    ax.legend(fontsize=8)


def _capability_figures(r: DicMapResult, eta: float, out: Path) -> list[Path]:
    plt = _plt()
    t = r.timing
    leads = -np.asarray(t.table.times)
    paths = []
    fig, ax = plt.subplots(figsize=(5, 3.6))
    _capability(ax, leads, t, eta, "lead before contact (s)")
    c = t.crossing
    ax.axvline(c.lead, color="k", lw=1)
    ax.axvspan(c.lead_lo, c.lead_hi, color="k", alpha=0.1, label="τ̂^c interval")
    ax.set_title(f"commitment lead τ̂^c = {c.lead:.3f} s")
    ax.invert_xaxis()
    paths.append(_save(fig, out / "capability_vs_lead.png"))
    by_time = sorted(r.capability.bins, key=lambda b: -b.lead)
    seps = np.array([b.separation for b in by_time])
    fig, ax = plt.subplots(figsize=(5, 3.6))
    _capability(ax, seps, t, eta, "kick-foot–ball separation (m)", lines=False)   # not monotone in time
    if t.sep_at_tc is not None:
        ax.axvline(t.sep_at_tc, color="k", lw=1)
        ax.set_title(f"separation at t̂^c = {t.sep_at_tc:.3f} m")
    ax.invert_xaxis()
    paths.append(_save(fig, out / "capability_vs_separation.png"))
    return paths


def _readability_figure(r: DicMapResult, out: Path) -> Path | None:
    read = r.timing.readability
    if read is None:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 3.6))
    acc = np.array([a.value for a in read.accuracy])
    lo = np.array([a.lo for a in read.accuracy])
    hi = np.array([a.hi for a in read.accuracy])
    ax.errorbar(read.leads, acc, yerr=_yerr(acc, lo, hi), marker="o", capsize=3, label="held-out accuracy")
    ax.axhline(1.0 / r.k, color="grey", ls=":", lw=1, label="chance")
    ax.axvline(r.timing.crossing.lead, color="k", lw=1, label="τ̂^c")
    ax.set_xlabel("lead before contact (s)")
    ax.set_ylabel("readability of the final side")
    ax.set_ylim(-0.03, 1.03)
    ax.invert_xaxis()
    ax.legend(fontsize=8)
    return _save(fig, out / "readability_vs_lead.png")


def _deferral_figure(r: DicMapResult, eta: float, out: Path) -> Path | None:
    d = r.deferral
    if not d.bins:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 3.6))
    leads = np.array([b.lead for b in d.bins])
    ci = [c.jeffreys() for c in d.saves]
    est = np.array([c.value for c in ci])
    ax.errorbar(leads, est, yerr=_yerr(est, np.array([c.lo for c in ci]), np.array([c.hi for c in ci])),
                marker="o", capsize=3, label="cover the true side at this lead")
    ax.axhline(eta, color="grey", ls="--", lw=1, label=f"η = {eta:g}")
    if r.timing.tau_d is not None:
        ax.axvline(r.timing.tau_d, color="k", lw=1, label=f"τ^d = {r.timing.tau_d:.3f} s")
    ax.set_xlabel("keeper switch lead before contact (s)")
    ax.set_ylabel("save rate")
    ax.set_ylim(-0.03, 1.03)
    ax.invert_xaxis()
    ax.legend(fontsize=8)
    return _save(fig, out / "deferral_vs_lead.png")


def _cdf(ax: Axes, x: np.ndarray, label: str) -> None:
    xs = np.sort(x)
    ax.plot(xs, np.arange(1, xs.size + 1) / xs.size, label=label)
    ax.set_ylabel("posterior CDF")


def _posterior_figure(draws: PosteriorDraws, m: float, k: int, out: Path) -> Path:
    from scipy.stats import gaussian_kde

    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(9, 6.5))
    a, b, c, d = axes.ravel()
    grid = np.linspace(0, 1, 400)
    for name, x in (("p1 (matched)", draws.p1), ("pC (defer)", draws.pc), ("p2 (mismatched)", draws.p2)):
        dens = gaussian_kde(x)(grid) if np.ptp(x) > 1e-9 else np.zeros_like(grid)
        a.plot(grid, dens, label=name)
    a.set_xlabel("coverage")
    a.set_ylabel("posterior density")
    a.set_title("(a) coverage posteriors")
    a.legend(fontsize=8)
    _cdf(b, draws.r, "r")
    b.axvline(1.0 / k, color="grey", ls=":", lw=1, label="1/K")
    b.set_xlabel("r = (pC − p2)/(p1 − p2)")
    b.set_title("(b) posterior CDF of r")
    b.legend(fontsize=8)
    c.hist(draws.mu_bar, bins=40, range=(1.0 / k, 1.0), density=True, alpha=0.7, label="μ̄ posterior")
    c.axvline(m, color="k", lw=1.5, label=f"observed m = {m:.3f}")
    c.set_xlabel("concentration ceiling μ̄")
    c.set_title(f"(c) P(m > μ̄) = {float(np.mean(m > draws.mu_bar)):.2f}")
    c.legend(fontsize=8)
    _cdf(d, draws.gain, "gain")
    d.set_xlabel("deviation gain Expl(m)")
    d.set_title("(d) posterior CDF of deviation gain")
    fig.tight_layout()
    return _save(fig, out / "posterior_panels.png")


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path


def write_figures(r: DicMapResult, eta: float, out: Path) -> list[Path]:
    """Write every figure the result supports into ``out``; returns the paths written."""
    paths = _capability_figures(r, eta, out)
    for extra in (_readability_figure(r, out), _deferral_figure(r, eta, out)):
        if extra is not None:
            paths.append(extra)
    cov = r.coverage
    if cov is not None and cov.draws is not None and math.isfinite(cov.m):
        paths.append(_posterior_figure(cov.draws, cov.m, r.k, out))
    return paths
