"""One-off figure behind docs/RESULTS.md ("Reading the strike and waiting, seed by seed"); not a
tested tool. Usage, from the repository root:

    python docs/diagnostics/plot_race.py [--dashed=FAMILY] OUT.png FORCED_WAIT_OUTPUT ...

FORCED_WAIT_OUTPUT: files holding the JSON lines of ``docs/diagnostics/forced_wait.py 40 --modes=held
RUN#MEMBER ... nominal`` (other lines are skipped). Panel (a): what each run's pool member saves against the
nominal shooter when held ready until it sees the ball struck (its post-strike read), by learner iteration.
Panel (b): the still-ready share of each run's trace episodes (``responder_wait`` in ``metrics.jsonl``),
3-iteration moving average. One colour per run; with ``--dashed=FAMILY`` (runs named ``FAMILY-sSEED``) one colour
per seed, that family's runs dashed and the others solid, to set two settings side by side. An existing OUT.png is
not overwritten.
"""
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

args = sys.argv[1:]
dashed = next((a.split("=", 1)[1] for a in args if a.startswith("--dashed=")), "")
args = [a for a in args if not a.startswith("--dashed=")]
out = Path(args[0])
if out.exists():
    sys.exit(f"error: {out} exists (not overwritten)")
points: dict[str, list[tuple[int, float]]] = {}
for name in args[1:]:
    for line in Path(name).read_text().splitlines():
        if line.startswith("{"):
            row = json.loads(line)
            cell = row["nominal/held"]
            points.setdefault(row["run"].split("#")[0], []).append((row["learner_iteration"], cell["save"] / cell["n"]))
fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
names = {run: Path(run).name.rsplit("-s", 1) for run in points}
seeds = sorted({n[-1] for n in names.values()})
for i, (run, pts) in enumerate(sorted(points.items())):
    colour = f"C{seeds.index(names[run][-1])}" if dashed else f"C{i}"
    style = "--" if dashed and names[run][0] == dashed else "-"
    pts.sort()
    a.plot([p[0] for p in pts], [p[1] for p in pts], "o" + style, color=colour, label=Path(run).name)
    with open(f"{run}/metrics.jsonl") as f:
        rows = [r for r in map(json.loads, f) if "responder_wait" in r]
    it = np.array([r["iteration"] for r in rows])
    wait = np.array([r["responder_wait"] for r in rows])
    smooth = np.convolve(wait, np.ones(3) / 3, mode="valid")
    b.plot(it[1:-1], smooth, style, color=colour, label=Path(run).name)
a.set(xlabel="learner iteration of the pool member", ylabel="save rate vs nominal, held until the strike",
      title="(a) reading the strike", ylim=(0, 1))
b.set(xlabel="iteration", ylabel="still-ready share before contact (trace)", title="(b) waiting", ylim=(0, 1))
for ax in (a, b):
    ax.grid(alpha=0.3)
a.legend(fontsize=8)
fig.tight_layout()
fig.savefig(out, dpi=120)
print(out)
