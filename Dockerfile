# Two images from this file, both running staf-track (and staf-batch, with --build-arg WITH_BATCH=1):
#   GPU, onnxruntime's CUDA provider (the default target):
#     docker build -t staf . && docker run --gpus all -v $PWD:/data staf /data/video.mp4 -o /data/tracks.json
#   CPU, OpenVINO through onnxruntime's plugin provider where the model card's accuracy check
#   allows it, else onnxruntime's CPU provider (--provider auto):
#     docker build --target cpu -t staf:cpu . && docker run -v $PWD:/data staf:cpu /data/video.mp4 -o /data/tracks.json
# Every Python package is pinned in docker/*.txt. Docker cannot be run where this is developed:
# `python docker/verify.py` checks this file without it (README, "Docker").

FROM python:3.12-slim-bookworm AS cpu
ENV VIRTUAL_ENV=/opt/venv
ENV PATH=$VIRTUAL_ENV/bin:$PATH
RUN python -m venv $VIRTUAL_ENV
WORKDIR /opt/staf
# Numba's compiled kernels are cached at build time (the warm-up run below) and used from there.
ENV NUMBA_CACHE_DIR=/opt/staf/numba-cache
ARG WITH_BATCH=0
COPY docker/runtime-cpu.txt docker/batch.txt docker/
RUN pip install --no-cache-dir -r docker/runtime-cpu.txt \
 && if [ "$WITH_BATCH" = 1 ]; then pip install --no-cache-dir -r docker/batch.txt; fi
COPY pyproject.toml setup.py README.md LICENSE ./
COPY staf_deploy staf_deploy
COPY export export
COPY cli cli
COPY models models
COPY samples samples
RUN pip install --no-cache-dir --no-deps . \
 && staf-track samples/vtest-walkers.mp4 -o /tmp/warm.json --max-frames 2 --quiet \
 && rm /tmp/warm.json
ENTRYPOINT ["staf-track", "--provider", "auto"]

FROM nvidia/cuda:12.8.1-cudnn-runtime-ubuntu24.04 AS gpu
RUN apt-get update \
 && apt-get install -y --no-install-recommends python3 python3-venv \
 && rm -rf /var/lib/apt/lists/*
ENV VIRTUAL_ENV=/opt/venv
ENV PATH=$VIRTUAL_ENV/bin:$PATH
RUN python3 -m venv $VIRTUAL_ENV
WORKDIR /opt/staf
ENV NUMBA_CACHE_DIR=/opt/staf/numba-cache
ARG WITH_BATCH=0
# onnxruntime-gpu instead of the CPU onnxruntime the package asks for (both install the same
# module), so the pinned dependencies go in first and the package itself without them.
COPY docker/runtime-gpu.txt docker/batch.txt docker/
RUN pip install --no-cache-dir -r docker/runtime-gpu.txt \
 && if [ "$WITH_BATCH" = 1 ]; then pip install --no-cache-dir -r docker/batch.txt; fi
COPY pyproject.toml setup.py README.md LICENSE ./
COPY staf_deploy staf_deploy
COPY export export
COPY cli cli
COPY models models
COPY samples samples
RUN pip install --no-cache-dir --no-deps . \
 && staf-track samples/vtest-walkers.mp4 -o /tmp/warm.json --max-frames 2 --provider cpu --quiet \
 && rm /tmp/warm.json
ENTRYPOINT ["staf-track", "--provider", "auto"]
