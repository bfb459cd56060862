# `ray up` for machines you already have (Ray's "local" on-premise provider): one head, listed workers.
#   ray get-auth-token --generate                  # once, on your laptop: writes ~/.ray/auth_token
#   ray up deploy/cluster/ray-up.yaml              # copies the code and the token, starts Ray
#   ray dashboard deploy/cluster/ray-up.yaml       # SSH tunnel: dashboard on http://127.0.0.1:8265
#   ray exec deploy/cluster/ray-up.yaml 'cd ~/slamuzero && slamuzero train --address auto --config configs/local.yaml'
#   ray down deploy/cluster/ray-up.yaml
# Security defaults: the token file is copied to every node and RAY_AUTH_MODE=token is set in every
# start command, so no node runs without auth; the dashboard binds the head's 127.0.0.1 (use the
# SSH tunnel above); run Prometheus on the head with deploy/cluster/prometheus.yml.
cluster_name: slamuzero

provider:
  type: local
  head_ip: 10.0.0.10                  # replace with your machines
  worker_ips: [10.0.0.11, 10.0.0.12]

auth:
  ssh_user: ubuntu
  # ssh_private_key: ~/.ssh/id_ed25519

max_workers: 2                       # the local provider uses every listed worker
upscaling_speed: 1.0
idle_timeout_minutes: 5

file_mounts:
  "~/slamuzero": "."                  # the repository (run `ray up` from its root)
  "~/.ray/auth_token": "~/.ray/auth_token"

rsync_exclude: [".venv", ".git", "runs", "out", "**/__pycache__"]

# Python 3.11 and the same Ray (2.60) on every node.
setup_commands:
  - python3.11 -m venv ~/slamuzero-venv || true
  - ~/slamuzero-venv/bin/pip install -q -e ~/slamuzero
  - grep -q slamuzero-venv ~/.bashrc || echo 'source ~/slamuzero-venv/bin/activate' >> ~/.bashrc

head_setup_commands: []
worker_setup_commands: []

head_start_ray_commands:
  - source ~/slamuzero-venv/bin/activate && ray stop
  - >-
    source ~/slamuzero-venv/bin/activate && ulimit -n 65536 &&
    RAY_AUTH_MODE=token ray start --head --port=6379 --dashboard-host=127.0.0.1
    --metrics-export-port=8080 --resources='{"learner": 1}'
    --autoscaling-config=~/ray_bootstrap_config.yaml --disable-usage-stats

worker_start_ray_commands:
  - source ~/slamuzero-venv/bin/activate && ray stop
  - >-
    source ~/slamuzero-venv/bin/activate && ulimit -n 65536 &&
    RAY_AUTH_MODE=token ray start --address=$RAY_HEAD_IP:6379 --metrics-export-port=8080
    --resources='{"rollout": 4}' --disable-usage-stats
