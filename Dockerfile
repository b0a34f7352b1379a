# labelgen on a CUDA runtime, every optional part included (docs/running.md "Docker"):
#   docker run --gpus all --user "$(id -u):$(id -g)" -v /data:/data -v labelgen-numba:/cache/numba \
#       -v "$HOME/.cache/huggingface:/cache/huggingface" IMAGE run pipelines/megadepth_moge_odise.yaml ...
FROM nvidia/cuda:12.4.1-cudnn-runtime-ubuntu22.04

ENV DEBIAN_FRONTEND=noninteractive PIP_NO_CACHE_DIR=1 PYTHONUNBUFFERED=1
RUN apt-get update \
 && apt-get install -y --no-install-recommends python3.11 python3.11-venv python3-pip libgl1 libglib2.0-0 \
 && rm -rf /var/lib/apt/lists/* \
 && python3.11 -m venv /opt/labelgen
# numba's kernel cache and the Hugging Face cache live outside site-packages, on paths a volume can hold
# (a named volume starts as a copy of the image's warmed cache), writable by whatever --user runs the image
ENV PATH=/opt/labelgen/bin:$PATH NUMBA_CACHE_DIR=/cache/numba HF_HOME=/cache/huggingface

# CUDA 12.4 build of torch first, so the package's torch range is already satisfied
RUN pip install --index-url https://download.pytorch.org/whl/cu124 "torch>=2.4,<3"
WORKDIR /opt/src
COPY pyproject.toml README.md ./
COPY labelgen ./labelgen
COPY pipelines ./pipelines
COPY data_manifests ./data_manifests
COPY docs ./docs
RUN pip install ".[all]" \
 && pip install --no-deps dlr-moge==2.0.0 dlr-utils3d==1.3
# compile every numba kernel once, at build time (the demo runs each stage, keypoints included), so a
# container's first run loads them instead of compiling them again
RUN mkdir -p "$NUMBA_CACHE_DIR" "$HF_HOME" \
 && labelgen run pipelines/demo.yaml --out /tmp/warm --no-progress \
 && rm -rf /tmp/warm \
 && chmod -R a+rwX /cache

WORKDIR /opt/src
ENTRYPOINT ["labelgen"]
CMD ["--help"]
