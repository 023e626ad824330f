"""Suite-wide settings: keep every Ray process on the loopback interface, render offscreen."""

import os

# Ray replaces 127.0.0.1 with the machine's outward address unless cluster mode is off; tests must only
# ever talk over loopback, so turn that resolution off for this process and every child it starts.
os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("WANDB_MODE", "offline")
os.environ.setdefault("WANDB_SILENT", "true")
