# One image for the Dask scheduler, the workers and the REST API (docker-compose.yml runs it three ways).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    # compiled kernels: built into the image below, shared by every process of a container; every
    # process uses /opt/tbtss/numba-cache/<hash of the core's sources> (tbtss_core/numba_cache.py)
    TBTSS_NUMBA_CACHE_DIR=/opt/tbtss/numba-cache \
    # one single-threaded worker process per core: no thread pools inside a worker
    NUMBA_NUM_THREADS=1 \
    OMP_NUM_THREADS=1 \
    MKL_NUM_THREADS=1 \
    OPENBLAS_NUM_THREADS=1 \
    # Dask trims freed memory; keep numpy temporaries below 16 MiB off mmap (docs/pipeline.md)
    MALLOC_TRIM_THRESHOLD_=65536 \
    MALLOC_MMAP_THRESHOLD_=16777216 \
    TBTSS_STORE=/data/studies

WORKDIR /opt/tbtss/src
COPY pyproject.toml README.md constraints.txt ./
COPY tbtss_core ./tbtss_core
COPY workers ./workers
COPY service ./service

RUN pip install -c constraints.txt ".[service]" \
    && mkdir -p /opt/tbtss/numba-cache /data/studies /run/tbtss \
    # from outside the source tree: numba files a kernel under its source's folder, and the
    # containers import the installed package, not /opt/tbtss/src
    && (cd / && python -m workers.warmup) \
    && useradd --create-home --uid 1000 tbtss \
    && chown -R tbtss:tbtss /opt/tbtss/numba-cache /data /run/tbtss

USER tbtss
WORKDIR /data
VOLUME ["/data/studies"]
# 8786 Dask scheduler, 8787 Dask dashboard, 8000 REST API
EXPOSE 8786 8787 8000
CMD ["tbtss", "--help"]
