# Image for the Python services (wind server, trainer). Build: docker build -t windsar .
# torch is pinned to 2.13.0; to get the CPU-only wheel pass your CPU wheel index as a build arg, e.g.
#   docker build --build-arg PIP_EXTRA_INDEX_URL=<your CPU wheel index> -t windsar .
FROM python:3.11-slim
ARG PIP_EXTRA_INDEX_URL=""
ENV PIP_EXTRA_INDEX_URL=${PIP_EXTRA_INDEX_URL} PYTHONUNBUFFERED=1 OMP_NUM_THREADS=1
RUN apt-get update -qq && apt-get install -y -qq --no-install-recommends libgl1 libglib2.0-0 && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY pyproject.toml README.md ./
COPY protocol protocol
COPY sim_server sim_server
COPY wind_server wind_server
COPY trainer trainer
COPY benchmarks benchmarks
RUN pip install --no-cache-dir -e .
COPY checkpoints checkpoints
COPY data data
