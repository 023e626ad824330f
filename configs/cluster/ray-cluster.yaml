# Ray cluster-launcher config for penalty-league: one head node plus N CPU worker nodes that you already
# have (on-premise / "local" provider: plain Linux machines reachable over SSH).
#
#   ray up configs/cluster/ray-cluster.yaml            # run from the repository root (file_mounts uses ".")
#   ray exec configs/cluster/ray-cluster.yaml \
#       'cd ~/penalty-league && .venv/bin/python -m league.run --config configs/default.yaml workers.num_workers=30'
#   ray down configs/cluster/ray-cluster.yaml
#
# Use the repository's own venv for `ray` (`.venv/bin/ray up ...`): the Ray version on your machine and on the
# nodes must be the same, and `make setup` installs the version pinned in constraints.txt on every node.
#
# EDIT before use:
#   - provider.head_ip / provider.worker_ips: your machines (N workers = number of worker_ips).
#   - auth.ssh_user / auth.ssh_private_key: an account that can SSH into every node without a password.
#   - every node needs python3 (>= 3.11), make, rsync and, for MuJoCo offscreen rendering, libegl1 and
#     libgl1-mesa-dri (see README); nothing else is preinstalled by this file.
#   - league.run on the head connects to this cluster through workers.ray_address=auto (the default).
#
# For a cloud instead of fixed hosts, replace `provider` with e.g.
#   provider: {type: aws, region: us-west-2, cache_stopped_nodes: false}
# and add `available_node_types` (head: m6i.2xlarge, workers: c6i.8xlarge with min_workers/max_workers) and
# `head_node_type`, as in Ray's aws/example-full.yaml; setup and start commands below stay as they are.

cluster_name: penalty-league

provider:
  type: local
  head_ip: 10.0.0.10              # EDIT: head node address
  worker_ips:                     # EDIT: one entry per CPU worker node
    - 10.0.0.11
    - 10.0.0.12

auth:
  ssh_user: ubuntu                # EDIT: login on every node
  ssh_private_key: ~/.ssh/id_ed25519   # EDIT: key that this user accepts on every node

# Keep every listed worker in the cluster (on-premise nodes are not started and stopped).
min_workers: 2                    # EDIT: = number of worker_ips
max_workers: 2                    # EDIT: = number of worker_ips
upscaling_speed: 1.0
idle_timeout_minutes: 5

# The working tree is copied to ~/penalty-league on every node (rsync, from the directory where you run
# `ray up`); generated folders are left behind.
file_mounts:
  ~/penalty-league: .
rsync_exclude:
  - .venv
  - runs
  - wandb
  - "**/__pycache__"
  - "*.egg-info"
  - .git

# `make setup` builds ~/penalty-league/.venv with the pinned versions (CPU PyTorch, MuJoCo, Ray, ...).
setup_commands:
  - cd ~/penalty-league && make setup
head_setup_commands: []
worker_setup_commands: []

# Ray from the project venv; the head also runs the league driver (python -m league.run).
head_start_ray_commands:
  - ~/penalty-league/.venv/bin/ray stop
  - ulimit -n 65536; ~/penalty-league/.venv/bin/ray start --head --port=6379 --autoscaling-config=~/ray_bootstrap_config.yaml --dashboard-host=0.0.0.0
worker_start_ray_commands:
  - ~/penalty-league/.venv/bin/ray stop
  - ulimit -n 65536; ~/penalty-league/.venv/bin/ray start --address=$RAY_HEAD_IP:6379
