# One image for the API and the workers.
#   CPU (default):  docker build -t sketch2motion .
#   CUDA:           docker build -t sketch2motion:cuda \
#                     --build-arg TORCH_INDEX_URL=https://download.pytorch.org/whl/cu128 \
#                     --build-arg EXTRAS=diffusion .
ARG PYTHON_IMAGE=python:3.11-slim-bookworm
FROM ${PYTHON_IMAGE}

ARG TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu
ARG TORCH_VERSION=2.13.0
ARG EXTRAS=""

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    HF_HUB_OFFLINE=1 \
    TRANSFORMERS_OFFLINE=1 \
    S2M_DATABASE_URL=sqlite:////data/sketch2motion.db \
    S2M_ARTIFACT_ROOT=/data/artifacts

# libgomp: torch's OpenMP runtime on slim images. libEGL + Mesa: the preview's OpenGL renderer
# (llvmpipe on a CPU; without them the preview falls back to the torch rasterizer).
RUN apt-get update \
    && apt-get install -y --no-install-recommends libgomp1 libegl1 libegl-mesa0 libgl1-mesa-dri \
    && rm -rf /var/lib/apt/lists/*

RUN useradd --create-home --uid 10001 --shell /usr/sbin/nologin app \
    && mkdir -p /data/artifacts && chown -R app:app /data

WORKDIR /app
# torch first, from the index the build asked for (CPU wheels unless told otherwise), so the
# project's own install below finds it satisfied and never pulls a CUDA build by accident.
RUN pip install --index-url "${TORCH_INDEX_URL}" "torch==${TORCH_VERSION}"

COPY pyproject.toml README.md alembic.ini ./
COPY pipeline ./pipeline
COPY store ./store
COPY worker ./worker
COPY api ./api
COPY migrations ./migrations
# Editable, so migrations/ stays beside store/ where the code looks for it.
RUN pip install -e ".${EXTRAS:+[$EXTRAS]}"

USER app
VOLUME ["/data"]
EXPOSE 8000

# S2M_ROLE=api checks /healthz; S2M_ROLE=worker pings this container's Celery node.
HEALTHCHECK --interval=30s --timeout=10s --start-period=60s --retries=3 \
    CMD ["python", "-m", "worker.healthcheck"]

CMD ["sketch2motion", "serve", "--host", "0.0.0.0", "--port", "8000"]
