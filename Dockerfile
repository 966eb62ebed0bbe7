# retarget as a container job: runs any pipeline headless (EGL on Mesa llvmpipe, no GPU).
#   docker build -t retarget .
#   docker run --rm -v "$PWD/clips:/data:ro" -v "$PWD/out:/out" retarget run pipelines/main.toml --clips /data --out /out
# Stage 1 builds a wheel; stage 2 installs it on a slim base with the GL runtime only.

FROM python:3.11-slim-bookworm AS build
WORKDIR /src
COPY pyproject.toml README.md ./
COPY retarget ./retarget
RUN pip install --no-cache-dir build==1.2.2 \
 && python -m build --wheel --outdir /wheels .

FROM python:3.11-slim-bookworm
# EGL + Mesa (llvmpipe) for pyrender offscreen; no X server, no GPU.
RUN apt-get update \
 && apt-get install -y --no-install-recommends \
      libegl1 libegl-mesa0 libgl1-mesa-dri libgl1 libxrender1 libglu1-mesa \
 && rm -rf /var/lib/apt/lists/*
COPY --from=build /wheels /wheels
# The package is the wheel just built (its [fast] extra adds libigl); hadolint cannot
# see a version in a wheel path, hence the ignore.
# hadolint ignore=DL3013
RUN for w in /wheels/*.whl; do pip install --no-cache-dir "${w}[fast]"; done && rm -rf /wheels
# Pipelines and the sample data ship in the image; mount your own at /pipelines or /data.
WORKDIR /app
COPY pipelines ./pipelines
COPY data ./data
RUN useradd --create-home --uid 10001 retarget \
 && mkdir -p /data /out \
 && chown retarget:retarget /out
USER 10001
ENV PYOPENGL_PLATFORM=egl \
    PYTHONUNBUFFERED=1
VOLUME ["/data", "/out"]
HEALTHCHECK --interval=60s --timeout=10s --retries=1 CMD ["retarget", "--help"]
ENTRYPOINT ["retarget"]
CMD ["run", "pipelines/main.toml", "--clips", "/data", "--out", "/out"]
