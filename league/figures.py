"""Figures of a league run, from its ``metrics.jsonl`` (one JSON object per learner iteration).

:func:`training_dynamics_figure` draws the paper's "League training dynamics" figure: (a) live save rate,
(b) initiator switches per episode, (c) responder action std, (d) save rate against the frozen archive,
all against the learner iteration; then, where the metrics carry them, (e) the policy entropy of both roles
and (f) NashConv of the meta-strategy with the pool sizes. Missing keys, ``None`` and non-finite values are
gaps: a series with a few values (the archive evaluation runs only every ``archive_every`` iterations) is
drawn through the points it has, and a panel with no values says so.

CLI::

    python -m league.figures RUN_DIR            # writes RUN_DIR/figures/training_dynamics.png
"""

from __future__ import annotations

import argparse
import json
import math
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

FIGURES_DIR = "figures"
TRAINING_DYNAMICS_PNG = "training_dynamics.png"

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


def _has(metrics: Sequence[Mapping[str, Any]], *keys: str) -> bool:
    return any(np.isfinite(series(metrics, k)[1]).any() for k in keys)


def training_dynamics_figure(metrics: Sequence[Mapping[str, Any]], out_png: str | os.PathLike[str],
                             title: str = "League training dynamics") -> Path:
    """Render the training-dynamics figure from per-iteration metrics rows to ``out_png``; return its path.

    Reads ``iteration``, ``live_save_rate``, ``switches_per_episode``, ``responder_action_std``,
    ``save_rate_vs_archive`` and, when present, ``initiator/entropy``, ``responder/entropy``, ``restricted_nashconv``,
    ``pool_initiator``, ``pool_responder``. Any of them may be missing or None. The PNG is written atomically
    (temp file, rename); parent folders are created.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    rows = list(metrics)
    extra_entropy = _has(rows, "initiator/entropy", "responder/entropy")
    extra_nash = _has(rows, "restricted_nashconv", "pool_initiator", "pool_responder")
    n_panels = 4 + extra_entropy + extra_nash
    ncols = 3 if n_panels > 4 else 2
    nrows = math.ceil(n_panels / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.6 * ncols, 3.3 * nrows), sharex=True, squeeze=False,
                             layout="constrained")
    flat = list(axes.flat)
    for ax in flat[n_panels:]:
        ax.set_visible(False)
    letters = iter("abcdef")

    def panel(ax: Any, name: str, ylabel: str) -> None:
        ax.set_title(f"({next(letters)}) {name}", loc="left", fontsize=10)
        ax.set_ylabel(ylabel, fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=8)

    # the four single-series panels: (key, title, y label, colour, y limits (None: from 0), empty-panel note)
    rate = (-0.03, 1.03)
    singles = (("live_save_rate", "live save rate", "save rate", _RESP_COLOR, rate, "live_save_rate"),
               ("switches_per_episode", "initiator switches per episode", "switches / episode", _INIT_COLOR, None,
                "switches_per_episode"),
               ("responder_action_std", "responder action std", "std of responder action", _RESP_COLOR, None,
                "responder_action_std"),
               ("save_rate_vs_archive", "save rate vs frozen archive", "save rate", _ARCHIVE_COLOR, rate,
                "archive evaluations"))
    for ax, (key, name, ylabel, color, ylim, note) in zip(flat, singles, strict=False):
        panel(ax, name, ylabel)
        if not _plot(ax, *series(rows, key), color):
            _empty(ax, note)
        elif ylim is None:
            ax.set_ylim(bottom=0)
        else:
            ax.set_ylim(*ylim)

    i = 4
    if extra_entropy:
        ax = flat[i]
        i += 1
        panel(ax, "policy entropy", "entropy (nats)")
        drawn = [_plot(ax, *series(rows, "initiator/entropy"), _INIT_COLOR, "initiator"),
                 _plot(ax, *series(rows, "responder/entropy"), _RESP_COLOR, "responder")]
        if any(drawn):
            ax.legend(fontsize=8, frameon=False)
            ax.set_ylim(bottom=0)
    if extra_nash:
        ax = flat[i]
        panel(ax, "NashConv and pool size", "NashConv")
        handles = []
        nx, ny = series(rows, "restricted_nashconv")
        if _plot(ax, nx, ny, "0.15", "NashConv"):
            handles += ax.get_lines()[-1:]
            # an LP solve leaves NashConv at ~1e-17 where it is zero: keep the axis on a readable scale
            finite = ny[np.isfinite(ny)]
            ax.set_ylim(0, max(float(finite.max()) * 1.1 if finite.size else 0.0, 0.05))
        else:
            _empty(ax, "restricted_nashconv")
        if _has(rows, "pool_initiator", "pool_responder"):
            twin = ax.twinx()
            twin.tick_params(labelsize=8)
            twin.set_ylabel("pool members", fontsize=9)
            # initiator wide and pale under a dashed responder line: both stay visible when the sizes agree
            pools = (("pool_initiator", _INIT_COLOR, "initiator pool", {"linewidth": 3.0, "alpha": 0.45}),
                     ("pool_responder", _RESP_COLOR, "responder pool", {"linewidth": 1.2, "linestyle": "--"}))
            for key, color, label, style in pools:
                x, y = series(rows, key)
                ok = np.isfinite(y)
                if ok.any():
                    handles += twin.step(x[ok], y[ok], where="post", color=color, label=label, **style)
            twin.set_ylim(bottom=0)
            twin.yaxis.set_major_locator(MaxNLocator(integer=True))
        if handles:
            top = twin if _has(rows, "pool_initiator", "pool_responder") else ax
            top.legend(handles=handles, labels=[h.get_label() for h in handles], fontsize=8, framealpha=0.8,
                       loc="center right")

    for j in range(n_panels):
        flat[j].xaxis.set_major_locator(MaxNLocator(integer=True))
        if j + ncols >= n_panels:           # nothing drawn below this panel: label its x axis
            flat[j].set_xlabel("iteration", fontsize=9)
            flat[j].tick_params(labelbottom=True)
    if not rows:
        fig.text(0.5, 0.5, "no metrics yet", ha="center", va="center", fontsize=12, color="0.4")
    fig.suptitle(title, fontsize=12)

    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    os.close(fd)
    try:
        fig.savefig(tmp, format="png", dpi=130)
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
    """``python -m league.figures RUN_DIR [--out PNG]``: draw the training-dynamics figure of a run."""
    parser = argparse.ArgumentParser(prog="python -m league.figures", description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", help="run directory holding metrics.jsonl")
    parser.add_argument("--out", help=f"output PNG (default RUN_DIR/{FIGURES_DIR}/{TRAINING_DYNAMICS_PNG})")
    args = parser.parse_args(argv)
    run_dir = Path(args.run_dir)
    metrics_path = run_dir / "metrics.jsonl"
    if not metrics_path.is_file():
        parser.exit(2, f"error: {metrics_path} not found\n")
    out = training_dynamics_figure(load_metrics(metrics_path),
                                   args.out or run_dir / FIGURES_DIR / TRAINING_DYNAMICS_PNG)
    print(out)
    return 0


__all__ = ["FIGURES_DIR", "TRAINING_DYNAMICS_PNG", "load_metrics", "main", "series", "training_dynamics_figure"]

if __name__ == "__main__":
    raise SystemExit(main())
