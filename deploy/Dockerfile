# One image for every service (the command picks which; see deploy/topology.yaml).
#   docker build -f deploy/Dockerfile -t scgrasp:latest .        (from the repository root)
# The build context is the repository root; deploy/Dockerfile.dockerignore keeps .venv, data/,
# out/ and training state out of it.
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MPLCONFIGDIR=/tmp/matplotlib

# The system libraries scripts/setup.sh installs (PyBullet / Open3D / torch need them).
RUN apt-get update \
    && apt-get install -y --no-install-recommends libusb-1.0-0 libgl1 libgomp1 libegl1 \
    && rm -rf /var/lib/apt/lists/*

# torch first, the CPU build (its own layer: the largest and the least often changed).
RUN pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu

# A non-root user; its cache folder exists so that a named volume mounted there is writable.
RUN useradd --create-home --uid 10001 --shell /usr/sbin/nologin scgrasp \
    && mkdir -p /home/scgrasp/.cache/scgrasp \
    && chown -R scgrasp:scgrasp /home/scgrasp

WORKDIR /app
COPY pyproject.toml README.md ./
COPY scgrasp ./scgrasp
COPY services ./services
COPY orchestrator ./orchestrator
COPY benchmarks ./benchmarks
COPY deploy ./deploy
# Editable: the models stay where the services look for them (services/complete/checkpoints/,
# services/segment/category_model.pt and label_model.pt), inside the image.
RUN pip install -e . \
    && python -c "import scgrasp, services, orchestrator, torch; print('torch', torch.__version__)" \
    && ls services/complete/checkpoints/*.pt services/segment/category_model.pt \
        services/segment/label_model.pt

USER scgrasp

# 50050 orchestrator (public), 50051-50066 services, 51050-51066 /metrics.
EXPOSE 50050
# One check for every service: grpc.health.v1 on 127.0.0.1:$SCGRASP_GRPC_PORT (compose and
# Kubernetes set the port and their own start periods).
ENV SCGRASP_GRPC_PORT=50050
HEALTHCHECK --interval=10s --timeout=5s --start-period=120s --retries=3 \
    CMD ["python", "-m", "scgrasp.server.healthcheck", "--timeout", "3"]

CMD ["python", "-m", "orchestrator.server", "--host", "0.0.0.0", "--port", "50050", \
     "--metrics-port", "51050"]
