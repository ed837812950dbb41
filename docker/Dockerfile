# The wsweep image: one image for the coordinator, the workers and the user commands.
#   docker build -f docker/Dockerfile -t wsweep .      (from the repository root)
#   docker run --rm wsweep worker --connect tcp/HOST:7447 --procs 4
FROM python:3.11-slim

# numba caches compiled kernels here (site-packages is not writable by the user below).
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 NUMBA_CACHE_DIR=/tmp/numba-cache

WORKDIR /src
COPY pyproject.toml README.md ./
COPY wcore wcore
COPY wire wire
COPY coordinator coordinator
COPY worker worker
COPY wsweep wsweep
RUN pip install --no-cache-dir . && rm -rf /src

COPY configs /opt/wsweep/configs
RUN useradd --create-home --uid 1000 wsweep && mkdir /data /secrets && chown wsweep /data /secrets
USER wsweep
WORKDIR /data

# 7447: the coordinator's own Zenoh router.
EXPOSE 7447
ENTRYPOINT ["wsweep"]
CMD ["--help"]
