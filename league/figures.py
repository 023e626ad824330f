"""Figures of a league run, from its ``metrics.jsonl`` (one JSON object per learner iteration) and
``summary.json``.

:func:`training_dynamics_figure` draws the paper's "League training dynamics" panels against the learner
iteration — (a) save rate (training episodes, and the newest initiator against the newest responder with its
Jeffreys band), (b) initiator revisions per episode the body could act on, (c) responder action std, (d) save
rate against the frozen archive — and (e) both policies' entropy and (f) whether the keeper waits before
contact and covers the ball's side after it, with the concentration m of realized sides (:data:`PANELS`).
Missing keys, ``None`` and non-finite values are gaps; a panel with no values says so.
:func:`payoff_figure` draws the empirical payoff matrix with each cell's interval and count.

CLI::

    python -m league.figures RUN_DIR    # writes RUN_DIR/figures/training_dynamics.png (+ payoff_matrix.png)
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from common.cli import OneLineParser

FIGURES_DIR = "figures"
TRAINING_DYNAMICS_PNG = "training_dynamics.png"
PAYOFF_PNG = "payoff_matrix.png"

_INIT_COLOR, _RESP_COLOR, _ARCHIVE_COLOR = "#1f77b4", "#d62728", "#2ca02c"


def _value(row: Mapping[str, Any], key: str) -> float:
    v = row.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return math.nan
    return float(v) if math.isfinite(v) else math.nan


def series(metrics: Sequence[Mapping[str, Any]], key: str) -> tuple[np.ndarray, np.ndarray]:
    """(iterations, values) of ``key``, sorted by iteration; missing/None/non-finite values are NaN.

    A row without a usable ``iteration`` takes its position in ``metrics`` (1-based) instead.
    """
    xs = np.array([_value(r, "iteration") for r in metrics], dtype=float)
    xs = np.where(np.isnan(xs), np.arange(1, len(metrics) + 1), xs)
    ys = np.array([_value(r, key) for r in metrics], dtype=float)
    order = np.argsort(xs, kind="stable")
    return xs[order], ys[order]


def _smooth(y: np.ndarray, window: int) -> np.ndarray:
    """Centred moving average over the finite values (NaN where a window holds none)."""
    ok = np.isfinite(y)
    kernel = np.ones(window)
    num = np.convolve(np.where(ok, y, 0.0), kernel, mode="same")
    den = np.convolve(ok.astype(float), kernel, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / den, np.nan)


def _plot(ax: Any, x: np.ndarray, y: np.ndarray, color: str, label: str | None = None) -> bool:
    """Draw one series through its finite points; long noisy series get a moving-average overlay."""
    ok = np.isfinite(y)
    if not ok.any():
        return False
    xo, yo = x[ok], y[ok]
    if len(xo) > 40:
        ax.plot(xo, yo, color=color, alpha=0.3, linewidth=0.8)
        ax.plot(xo, _smooth(yo, max(3, len(xo) // 20)), color=color, linewidth=1.8, label=label)
    else:
        sparse = ok.sum() < len(y)
        ax.plot(xo, yo, color=color, linewidth=1.5, marker="o" if sparse or len(xo) <= 20 else None,
                markersize=3.5, label=label)
    return True


def _empty(ax: Any, what: str) -> None:
    ax.text(0.5, 0.5, f"no {what} in the metrics", transform=ax.transAxes, ha="center", va="center",
            color="0.45", fontsize=9)


def _value_of(row: Mapping[str, Any], key: str, field: str) -> float:
    v = row.get(key)
    return _value(v, field) if isinstance(v, Mapping) else math.nan


def rate_series(metrics: Sequence[Mapping[str, Any]], key: str) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                          np.ndarray]:
    """(iterations, value, lo, hi) of a ``{value, lo, hi}`` metric (NaN where missing)."""
    xs, _ = series(metrics, "iteration")
    order = np.argsort(np.array([_value(r, "iteration") for r in metrics], dtype=float), kind="stable")
    rows = [metrics[i] for i in order]
    return xs, *(np.array([_value_of(r, key, f) for r in rows], dtype=float) for f in ("value", "lo", "hi"))


# Panels of the training-dynamics figure: (title, y label, y limits, series (key, label, colour)).
# Panels (a)-(d) are the paper's; (e)-(f) show what the body could act on and what the policies converge to.
_RATE = (-0.03, 1.03)
PANELS: tuple[tuple[str, str, tuple[float, float] | None, tuple[tuple[str, str, str], ...]], ...] = (
    ("save rate", "save rate", _RATE, (("live_save_rate", "training episodes", _RESP_COLOR),
                                       ("trace_save_rate", "newest vs newest (95 % CI)", "0.25"),
                                       ("scripted_save_rate", "training, vs scripted", _ARCHIVE_COLOR))),
    ("initiator revisions per episode (before contact)", "revisions / episode", None,
     (("switches_per_episode", "training", _INIT_COLOR), ("revisions_per_episode", "newest vs newest", "0.25"))),
    ("responder action std", "std of responder target (m)", None,
     (("responder_action_std", "training", _RESP_COLOR),)),
    ("save rate vs frozen archive", "save rate", _RATE, (("save_rate_vs_archive", "newest responder", _ARCHIVE_COLOR),
                                                         ("initiator_vs_archive", "newest initiator", _INIT_COLOR))),
    ("policy entropy", "entropy (nats)", None, (("initiator/entropy", "initiator", _INIT_COLOR),
                                                ("responder/entropy", "responder", _RESP_COLOR))),
    ("waiting, reading and concentration", "share", _RATE,
     (("responder_wait", "keeper still ready before contact", _RESP_COLOR),
      ("responder_read", "keeper covers the ball's side after contact", _ARCHIVE_COLOR),
      ("concentration_m", "concentration m of realized sides", _INIT_COLOR))),
)


def training_dynamics_figure(metrics: Sequence[Mapping[str, Any]], out_png: str | os.PathLike[str],
                             title: str = "League training dynamics") -> Path:
    """Render the training-dynamics figure (:data:`PANELS`) from per-iteration metrics rows to ``out_png``.

    Any key may be missing or None (a gap); a panel with no values says so. ``trace_save_rate`` is a
    ``{value, lo, hi}`` dict drawn with its interval band. The PNG is written atomically (temp file, rename);
    parent folders are created.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    rows = list(metrics)
    fig, axes = plt.subplots(2, 3, figsize=(14.5, 6.8), sharex=True, squeeze=False, layout="constrained")
    for letter, ax, (name, ylabel, ylim, keys) in zip("abcdef", axes.flat, PANELS, strict=True):
        ax.set_title(f"({letter}) {name}", loc="left", fontsize=10)
        ax.set_ylabel(ylabel, fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=8)
        drawn = 0
        for key, label, color in keys:
            if rows and isinstance(next((r.get(key) for r in rows if r.get(key) is not None), None), Mapping):
                x, v, lo, hi = rate_series(rows, key)
                ok = np.isfinite(v)
                if ok.any():
                    ax.fill_between(x[ok], lo[ok], hi[ok], color=color, alpha=0.15, linewidth=0)
                    drawn += _plot(ax, x, v, color, label)
            else:
                drawn += _plot(ax, *series(rows, key), color, label)
        if not drawn:
            _empty(ax, " / ".join(k for k, _, _ in keys))
        elif len(keys) > 1:
            ax.legend(fontsize=7, frameon=False)
        if ylim is not None:
            ax.set_ylim(*ylim)
        elif drawn:
            ax.set_ylim(bottom=0)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    for ax in axes[-1]:
        ax.set_xlabel("iteration", fontsize=9)
    if not rows:
        fig.text(0.5, 0.5, "no metrics yet", ha="center", va="center", fontsize=12, color="0.4")
    fig.suptitle(title, fontsize=12)
    return _save(fig, out_png)


#: Panels of the runs-compared figure: (metrics key, title).
COMPARE_PANELS: tuple[tuple[str, str], ...] = (
    ("live_save_rate", "save rate in training episodes"),
    ("scripted_save_rate", "save rate against the scripted shooters (training)"),
    ("responder_wait", "keeper still ready after a pre-contact decision"),
)


def compare_styles(labels: Sequence[str]) -> dict[str, tuple[str, str]]:
    """(colour, line style) per run label: a label ``NAME-sN`` is seed N of config NAME, so one colour per seed
    and one line style per config; a label without a seed suffix takes its position as its seed."""
    styles = ("-", "--", ":", "-.")
    parts = []
    for i, label in enumerate(labels):
        name, _, seed = label.rpartition("-s")
        parts.append((name, int(seed)) if name and seed.isdigit() else (label, i))
    groups = sorted({name for name, _ in parts})
    return {label: (f"C{seed % 10}", styles[groups.index(name) % len(styles)])
            for label, (name, seed) in zip(labels, parts, strict=True)}


def compare_figure(runs: Mapping[str, Sequence[Mapping[str, Any]]], out_png: str | os.PathLike[str],
                   title: str = "League runs compared") -> Path:
    """One line per run (label → its metrics rows) in each of :data:`COMPARE_PANELS`: how far apart runs of
    one config (seeds) or of two configs drift. Lines are 3-iteration centred moving averages over the
    raw points (drawn faint). Runs whose label ends in the same ``-sN`` seed suffix share a colour."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    look = compare_styles(list(runs))
    fig, axes = plt.subplots(1, len(COMPARE_PANELS), figsize=(15, 4.6), sharex=True, squeeze=False,
                             layout="constrained")
    for letter, ax, (key, name) in zip("abc", axes[0], COMPARE_PANELS, strict=True):
        ax.set_title(f"({letter}) {name}", loc="left", fontsize=10)
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=8)
        drawn = 0
        for label, rows in runs.items():
            x, y = series(list(rows), key)
            ok = np.isfinite(y)
            if not ok.any():
                continue
            color, style = look[label]
            ax.plot(x[ok], y[ok], color=color, alpha=0.2, linewidth=0.8, linestyle=style)
            ax.plot(x[ok], _smooth(y[ok], 3), color=color, linewidth=1.6, linestyle=style, label=label)
            drawn += 1
        if not drawn:
            _empty(ax, key)
        ax.set_ylim(*_RATE)
        ax.set_xlabel("iteration", fontsize=9)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    axes[0][0].set_ylabel("share", fontsize=9)
    handles, labels = axes[0][0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside right center", fontsize=8, frameon=False)
    fig.suptitle(title, fontsize=12)
    return _save(fig, out_png)


def payoff_figure(payoff: Mapping[str, Any], out_png: str | os.PathLike[str],
                  meta: Mapping[str, Sequence[float]] | None = None, title: str = "Empirical payoff matrix") -> Path:
    """The payoff matrix (save rate of responder member j against initiator member i) with each cell's
    Jeffreys 95 % interval and episode count, and the meta-strategy along the axes.

    ``payoff`` is ``summary.json``'s ``payoff`` (``save_rate``, ``lo``, ``hi``, ``episodes``)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    rate = np.array([[math.nan if v is None else v for v in row] for row in payoff["save_rate"]], dtype=float)
    lo = np.array([[math.nan if v is None else v for v in row] for row in payoff["lo"]], dtype=float)
    hi = np.array([[math.nan if v is None else v for v in row] for row in payoff["hi"]], dtype=float)
    n = np.array(payoff["episodes"], dtype=int)
    rows, cols = rate.shape
    size = max(4.0, 0.95 * max(rows, cols) + 2.5)
    fig, ax = plt.subplots(figsize=(size + 1.2, size), layout="constrained")
    im = ax.imshow(rate, vmin=0, vmax=1, cmap="RdYlGn", origin="upper")
    for i in range(rows):
        for j in range(cols):
            text = "—" if n[i, j] == 0 else f"{rate[i, j]:.2f}\n[{lo[i, j]:.2f}, {hi[i, j]:.2f}]\nn={n[i, j]}"
            ax.text(j, i, text, ha="center", va="center", fontsize=7 if max(rows, cols) > 6 else 8)
    xl = [f"R{j}" + (f"\n{meta['responder'][j]:.2f}" if meta else "") for j in range(cols)]
    yl = [f"I{i}" + (f" {meta['initiator'][i]:.2f}" if meta else "") for i in range(rows)]
    ax.set_xticks(range(cols), xl, fontsize=8)
    ax.set_yticks(range(rows), yl, fontsize=8)
    ax.set_xlabel("responder member (meta-strategy probability)" if meta else "responder member", fontsize=9)
    ax.set_ylabel("initiator member (meta-strategy probability)" if meta else "initiator member", fontsize=9)
    fig.colorbar(im, ax=ax, shrink=0.8, label="save rate (Jeffreys 95 % interval, episodes)")
    ax.set_title(title, fontsize=11)
    return _save(fig, out_png)


def capability_figure(result: Mapping[str, Any], out_png: str | os.PathLike[str]) -> Path:
    """A capability curve (``python -m league.evaluate RUN --responder all ...``): (a) the save rate of each
    swept member against the fixed opponent, with its Jeffreys 95 % interval, against the member's learner
    iteration; (b) the share of those episodes in which the keeper was still in its ready stance at contact
    (p̃C's count over all episodes) and its save rate from there. Written atomically."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    rows = list(result["curve"])
    x = np.array([r["learner_iteration"] for r in rows], dtype=float)
    v, lo, hi = (np.array([math.nan if r["save_rate"][k] is None else r["save_rate"][k] for r in rows], dtype=float)
                 for k in ("value", "lo", "hi"))
    n = np.array([r["save_rate"]["n"] for r in rows], dtype=float)
    ready = np.array([r["coverage_cells"]["pC"]["n"] for r in rows], dtype=float)
    ready_saved = np.array([r["coverage_cells"]["pC"]["k"] for r in rows], dtype=float)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), layout="constrained")
    other = "initiator" if result["swept"] == "responder" else "responder"
    ax = axes[0]
    # a Jeffreys interval need not contain the point rate (k = 0 has lo > 0): bars from the point, clipped at 0
    ax.errorbar(x, v, yerr=[np.clip(v - lo, 0, None), np.clip(hi - v, 0, None)], fmt="o-", color="tab:blue",
                capsize=3)
    ax.fill_between(x, lo, hi, color="tab:blue", alpha=0.12, linewidth=0)
    ax.set_title(f"(a) save rate of each {result['swept']} member vs {other} {result[other]}", loc="left", fontsize=10)
    ax.set_xlabel("learner iteration of the member", fontsize=9)
    ax.set_ylabel(f"save rate ({int(n.max()) if len(n) else 0} episodes, 95 % interval)", fontsize=9)
    ax.set_ylim(0, 1)
    ax.grid(True, alpha=0.3)
    ax = axes[1]
    with np.errstate(invalid="ignore", divide="ignore"):
        ax.plot(x, ready / n, "s-", color="tab:green", label="ready at contact (share of episodes)")
        ax.plot(x, np.where(ready > 0, ready_saved / ready, np.nan), "^--", color="tab:orange",
                label="saved when ready (p̃C)")
    ax.set_title("(b) the keeper's body at contact", loc="left", fontsize=10)
    ax.set_xlabel("learner iteration of the member", fontsize=9)
    ax.set_ylim(0, 1)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, frameon=False)
    fig.suptitle(f"Capability curve: {result['run_dir']} (seed {result['seed']})", fontsize=11)
    return _save(fig, out_png)


def _save(fig: Any, out_png: str | os.PathLike[str]) -> Path:
    import matplotlib.pyplot as plt

    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    os.close(fd)
    try:
        fig.savefig(tmp, format="png", dpi=130)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)                # mkstemp's 0600 is not what a figure should have
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    finally:
        plt.close(fig)
    return out


def load_metrics(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Rows of a ``metrics.jsonl``; blank lines and a torn last line (a run still writing) are skipped."""
    rows: list[dict[str, Any]] = []
    for line in Path(path).read_text().splitlines():
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(row, dict):
            rows.append(row)
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m league.figures RUN_DIR [--out PNG]``: draw the training-dynamics figure of a run;
    ``python -m league.figures RUN_DIR RUN_DIR ... --out PNG [--label NAME-sN ...]``: compare runs
    (:func:`compare_figure`), labelled by their directory names or by one ``--label`` each."""
    parser = OneLineParser(prog="python -m league.figures", description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", nargs="+", help="run directory holding metrics.jsonl (several: compare them)")
    parser.add_argument("--out", help=f"output PNG (default RUN_DIR/{FIGURES_DIR}/{TRAINING_DYNAMICS_PNG}; "
                                      "required when comparing runs)")
    parser.add_argument("--label", action="append", metavar="NAME-sN",
                        help="legend label of a compared run, once per RUN_DIR in order (default: the directory's "
                             "name); NAME-sN groups runs by config NAME and seed N, as directory names do")
    args = parser.parse_args(argv)
    if args.out and Path(args.out).suffix.lower() != ".png":     # e.g. RUN/metrics.jsonl: never written over
        parser.error(f"--out {args.out} must name a .png file (the figure is written as PNG)")
    run_dirs = [Path(d) for d in args.run_dir]
    for d in run_dirs:
        if not (d / "metrics.jsonl").is_file():
            parser.exit(2, f"error: {d / 'metrics.jsonl'} not found\n")
    if args.label is not None and len(run_dirs) == 1:
        parser.error("--label names compared runs: give two or more RUN_DIRs")
    if args.label is not None and len(args.label) != len(run_dirs):
        parser.error(f"--label is given {len(args.label)} times for {len(run_dirs)} run directories")
    if len(run_dirs) > 1:
        if not args.out:
            parser.error("--out is required when comparing several runs")
        labels = args.label or [d.resolve().name for d in run_dirs]
        if len(set(labels)) < len(labels):
            parser.error(f"two runs share a label: {labels} (name them with --label)")
        print(compare_figure({lab: load_metrics(d / "metrics.jsonl") for lab, d in zip(labels, run_dirs, strict=True)},
                             args.out))
        return 0
    run_dir = run_dirs[0]
    out = training_dynamics_figure(load_metrics(run_dir / "metrics.jsonl"),
                                   args.out or run_dir / FIGURES_DIR / TRAINING_DYNAMICS_PNG)
    print(out)
    summary = run_dir / "summary.json"
    if summary.is_file() and not args.out:
        data = json.loads(summary.read_text())
        print(payoff_figure(data["payoff"], run_dir / FIGURES_DIR / PAYOFF_PNG, data.get("meta_strategy")))
    return 0


__all__ = ["COMPARE_PANELS", "FIGURES_DIR", "PANELS", "PAYOFF_PNG", "TRAINING_DYNAMICS_PNG", "capability_figure",
           "compare_figure", "compare_styles", "load_metrics", "main", "payoff_figure", "rate_series", "series",
           "training_dynamics_figure"]

if __name__ == "__main__":
    raise SystemExit(main())
