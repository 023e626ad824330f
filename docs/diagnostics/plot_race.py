"""One-off figure behind docs/RESULTS.md ("Reading the strike and waiting, seed by seed"); not a
tested tool. Usage, from the repository root:

    python docs/diagnostics/plot_race.py OUT.png FORCED_WAIT_OUTPUT ...

FORCED_WAIT_OUTPUT: files holding the JSON lines of ``docs/diagnostics/forced_wait.py 40 --modes=held
RUN#MEMBER ... nominal`` (other lines are skipped). Panel (a): what each run's pool member saves against the
nominal shooter when held ready until it sees the ball struck (its post-strike read), by learner iteration.
Panel (b): the still-ready share of each run's trace episodes (``responder_wait`` in ``metrics.jsonl``),
3-iteration moving average. One colour per run. An existing OUT.png is not overwritten.
"""
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

out = Path(sys.argv[1])
if out.exists():
    sys.exit(f"error: {out} exists (not overwritten)")
points: dict[str, list[tuple[int, float]]] = {}
for name in sys.argv[2:]:
    for line in Path(name).read_text().splitlines():
        if line.startswith("{"):
            row = json.loads(line)
            cell = row["nominal/held"]
            points.setdefault(row["run"].split("#")[0], []).append((row["learner_iteration"], cell["save"] / cell["n"]))
fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
for i, (run, pts) in enumerate(sorted(points.items())):
    colour = f"C{i}"
    pts.sort()
    a.plot([p[0] for p in pts], [p[1] for p in pts], "o-", color=colour, label=Path(run).name)
    with open(f"{run}/metrics.jsonl") as f:
        rows = [r for r in map(json.loads, f) if "responder_wait" in r]
    it = np.array([r["iteration"] for r in rows])
    wait = np.array([r["responder_wait"] for r in rows])
    smooth = np.convolve(wait, np.ones(3) / 3, mode="valid")
    b.plot(it[1:-1], smooth, color=colour, label=Path(run).name)
a.set(xlabel="learner iteration of the pool member", ylabel="save rate vs nominal, held until the strike",
      title="(a) reading the strike", ylim=(0, 1))
b.set(xlabel="iteration", ylabel="still-ready share before contact (trace)", title="(b) waiting", ylim=(0, 1))
for ax in (a, b):
    ax.grid(alpha=0.3)
a.legend(fontsize=8)
fig.tight_layout()
fig.savefig(out, dpi=120)
print(out)
