# The same environment as `make setup`, as an image every node of a Ray cluster can run:
#   docker build -t reskill .      then use it as the head/worker image (RAY_ADDRESS on the driver).
FROM python:3.11-slim-bookworm

# MuJoCo's headless rendering (EGL, or OSMesa as a fallback) and git for DVC.
RUN apt-get update \
 && apt-get install -y --no-install-recommends git make libegl1 libgl1 libosmesa6 \
 && rm -rf /var/lib/apt/lists/*

ENV MUJOCO_GL=egl DVC_NO_ANALYTICS=1 MLFLOW_DISABLE_TELEMETRY=true RAY_USAGE_STATS_ENABLED=0 \
    PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /opt/reskill

# Dependencies first (their own layer, rebuilt only when the lock changes), torch alone and first,
# exactly as `make setup` does. Pass --build-arg TORCH_PIP_ARGS="--index-url <PyTorch CPU index>"
# for the CPU build (as on our 2-core machines); the default takes PyPI's CUDA build for GPU nodes.
ARG TORCH_PIP_ARGS=""
COPY requirements.lock pyproject.toml README.md ./
RUN python -m venv .venv \
 && .venv/bin/pip install --no-cache-dir torch==2.13.0 $TORCH_PIP_ARGS \
 && .venv/bin/pip install --no-cache-dir -r requirements.lock

COPY . .
RUN .venv/bin/pip install --no-cache-dir --no-deps -e . && .venv/bin/pip check && touch .venv/.installed
ENV PATH=/opt/reskill/.venv/bin:$PATH
CMD ["bash"]
