# One image for the API and the worker: `docker compose` picks the command.
FROM python:3.11.7-slim-bookworm

# Shared libraries that the OCP, gmsh and pymeshlab wheels link against
# (read off `ldd` of their extension modules).
RUN apt-get update \
    && apt-get install -y --no-install-recommends \
        libgl1 libglu1-mesa libopengl0 libx11-6 libxrender1 libxcursor1 libxfixes3 \
        libxext6 libxft2 libxinerama1 libfontconfig1 libfreetype6 libgomp1 curl \
    && rm -rf /var/lib/apt/lists/*

RUN useradd --create-home --uid 10001 to2cad
WORKDIR /srv/to2cad

# Dependencies first (cached layer), pinned by the same constraints file as CI.
COPY constraints.txt pyproject.toml README.md ./
COPY app ./app
COPY cli ./cli
COPY jobs ./jobs
COPY pipeline ./pipeline
COPY worker ./worker
RUN pip install --no-cache-dir -c constraints.txt . \
    && mkdir -p /data && chown to2cad:to2cad /data

USER to2cad
ENV TO2CAD_DATA_DIR=/data \
    NUMBA_CACHE_DIR=/home/to2cad/numba-cache \
    PYTHONUNBUFFERED=1
# Compile the numba kernels into the image (20-30 s once, not per container).
RUN cd /tmp && to2cad warmup
VOLUME ["/data"]
EXPOSE 8000

# Default: the API. The worker service overrides the command with `to2cad worker`.
CMD ["to2cad", "api", "--host", "0.0.0.0", "--port", "8000"]
