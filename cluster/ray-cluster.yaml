# A Ray cluster on machines you have (the cluster launcher's `local` provider), every node running
# the project's image (`docker build -t reskill .` on each node, or push it to a registry and
# set docker.image). Start it, then the paper grid, from your laptop:
#
#   ray up cluster/ray-cluster.yaml
#   ray exec cluster/ray-cluster.yaml 'cd /mnt/reskill/checkout && RAY_ADDRESS=auto RESKILL_RL_STORAGE=/mnt/reskill/storage make run SCALE=paper'
#   ray down cluster/ray-cluster.yaml
#
# RL trials keep their folders in the storage RESKILL_RL_STORAGE names (pipeline/rl/sweep/storage.py):
# here a folder of the NFS share every node mounts at /mnt/reskill; a bucket (s3://..., gs://...)
# works as well, with the nodes' credentials. The driver runs in the project's git checkout
# (/mnt/reskill/checkout here; only the head needs it) and gathers every trial from the storage
# (README, "Scales, clusters, parameters"). Build the image from the checkout's commit: the
# workers run the image's code. Token auth: the token file in the share is read by
# every node and by the driver (RAY_AUTH_TOKEN_PATH); create it once with
#   python -c "import secrets; print(secrets.token_hex(32))" > /mnt/reskill/ray_auth_token
# Checked against Ray's own schema by tests/test_cluster_files.py.
cluster_name: reskill

provider:
  type: local
  head_ip: 10.0.0.10               # your head machine
  worker_ips: [10.0.0.11, 10.0.0.12, 10.0.0.13]

auth:
  ssh_user: ubuntu
  ssh_private_key: ~/.ssh/id_ed25519

docker:
  image: reskill:latest
  container_name: reskill
  pull_before_run: false           # built on each node; true with a registry image
  run_options:
    - --ulimit nofile=65536:65536
    - --shm-size=8g                # Ray's object store lives in /dev/shm
    - -v /mnt/reskill:/mnt/reskill
    - -e RAY_AUTH_MODE=token
    - -e RAY_AUTH_TOKEN_PATH=/mnt/reskill/ray_auth_token
    - -e MLFLOW_TRACKING_URI=sqlite:////mnt/reskill/checkout/mlflow.db

# The local provider runs the machines listed above: no autoscaling.
max_workers: 3
idle_timeout_minutes: 5

# The image has the environment (`make setup`'s); the checkout reuses it.
setup_commands:
  - test -e /mnt/reskill/checkout/.venv || ln -s /opt/reskill/.venv /mnt/reskill/checkout/.venv

# No dashboard: the cluster is reached by its token only (docs/reliability.md).
head_start_ray_commands:
  - ray stop
  - ray start --head --port=6379 --include-dashboard=false --autoscaling-config=~/ray_bootstrap_config.yaml
worker_start_ray_commands:
  - ray stop
  - ray start --address=$RAY_HEAD_IP:6379
