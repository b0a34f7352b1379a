# labelgen on a CUDA runtime: `docker run --gpus all IMAGE run pipelines/megadepth_moge_odise.yaml ...`
FROM nvidia/cuda:12.4.1-cudnn-runtime-ubuntu22.04

ENV DEBIAN_FRONTEND=noninteractive PIP_NO_CACHE_DIR=1 PYTHONUNBUFFERED=1
RUN apt-get update \
 && apt-get install -y --no-install-recommends python3.11 python3.11-venv python3-pip libgl1 libglib2.0-0 \
 && rm -rf /var/lib/apt/lists/* \
 && python3.11 -m venv /opt/labelgen
ENV PATH=/opt/labelgen/bin:$PATH

# CUDA 12.4 build of torch first, so the package's torch range is already satisfied
RUN pip install --index-url https://download.pytorch.org/whl/cu124 "torch>=2.4,<3"
WORKDIR /opt/src
COPY pyproject.toml README.md ./
COPY labelgen ./labelgen
COPY pipelines ./pipelines
COPY data_manifests ./data_manifests
RUN pip install ".[cluster,teachers]" \
 && pip install --no-deps dlr-moge==2.0.0 dlr-utils3d==1.3

WORKDIR /opt/src
ENTRYPOINT ["labelgen"]
CMD ["--help"]
