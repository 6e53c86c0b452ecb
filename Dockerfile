# GPU server image: staf-track on onnxruntime's CUDA provider.
#   docker build -t staf . && docker run --gpus all -v $PWD:/data staf /data/video.mp4 -o /data/tracks.json
FROM nvidia/cuda:12.4.1-cudnn-runtime-ubuntu22.04

RUN apt-get update \
 && apt-get install -y --no-install-recommends python3 python3-pip \
 && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/staf
# onnxruntime-gpu instead of the CPU onnxruntime the package asks for (both install the same
# module), so the runtime's dependencies go in first and the package itself without them.
RUN pip3 install --no-cache-dir onnxruntime-gpu numpy opencv-python-headless numba click tqdm \
        motmetrics
COPY pyproject.toml README.md ./
COPY staf_deploy staf_deploy
COPY export export
COPY cli cli
COPY models models
COPY samples samples
RUN pip3 install --no-cache-dir --no-deps . \
 && NUMBA_CACHE_DIR=/opt/staf/numba-cache staf-track samples/vtest-walkers.mp4 -o /tmp/warm.json \
        --max-frames 2 --provider cpu --quiet && rm /tmp/warm.json

# Numba's compiled kernels were cached at build time; keep using that cache.
ENV NUMBA_CACHE_DIR=/opt/staf/numba-cache
ENTRYPOINT ["staf-track", "--provider", "auto"]
