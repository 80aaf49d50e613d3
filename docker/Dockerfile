# One image for every aislesight service; the service is the command:
#   docker run IMAGE tracker --zenoh-connect tcp/router:7447
#   docker run -p 8000:8000 IMAGE gateway --http-host 0.0.0.0
# Build from the repository root:  docker build -f docker/Dockerfile -t aislesight .
# Offline: put every wheel (and setuptools, wheel) in docker/wheelhouse/ first; the build then
# reads no index. Any base with python3 (>= 3.11) and its venv module works: --build-arg BASE=...
ARG BASE=python:3.12-slim

# ---- stage 1: wheels of the project and of every dependency (compilers may live here) ----
FROM ${BASE} AS wheels
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1 PYTHONDONTWRITEBYTECODE=1
WORKDIR /src
COPY docker/wheelhouse/ /wheelhouse/
COPY pyproject.toml README.md ./
COPY shared/ shared/
COPY services/ services/
RUN python3 -m venv /opt/build \
 && if ls /wheelhouse/*.whl >/dev/null 2>&1; then \
        set -- --no-index --find-links /wheelhouse; \
    fi \
 && /opt/build/bin/pip wheel "$@" --wheel-dir /wheels . \
 && rm -f /wheels/setuptools-*.whl /wheels/wheel-*.whl

# ---- stage 2: the runtime: the wheels installed offline, no compilers, a non-root user ----
FROM ${BASE} AS runtime
ARG UID=10001
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1 \
    PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 \
    PATH=/opt/aislesight/bin:$PATH \
    HOME=/home/aislesight \
    NUMBA_CACHE_DIR=/var/cache/aislesight/numba \
    AISLESIGHT_CACHE_DIR=/var/lib/aislesight/policies
RUN groupadd --gid ${UID} aislesight \
 && useradd --uid ${UID} --gid ${UID} --home-dir /home/aislesight --create-home \
        --shell /usr/sbin/nologin aislesight \
 && mkdir -p /var/cache/aislesight/numba /var/lib/aislesight/policies /etc/aislesight \
 && chown -R aislesight:aislesight /var/cache/aislesight /var/lib/aislesight
# the wheels are mounted from the first stage, not copied: no layer keeps them
RUN --mount=type=bind,from=wheels,source=/wheels,target=/tmp/wheels \
    python3 -m venv /opt/aislesight \
 && /opt/aislesight/bin/pip install --no-index --find-links /tmp/wheels aislesight \
 && /opt/aislesight/bin/pip uninstall --yes pip \
 && if command -v gcc cc >/dev/null 2>&1; then echo "a compiler is in the runtime" >&2; exit 1; fi
COPY --chown=root:root examples/paper/layout.json /usr/share/aislesight/layouts/paper.json
COPY --chown=root:root docker/healthcheck.py /opt/aislesight/healthcheck.py
COPY --chown=root:root deploy/zenoh/ /etc/aislesight/zenoh/
USER aislesight
WORKDIR /home/aislesight
VOLUME ["/var/lib/aislesight/policies"]
EXPOSE 8000
# SIGTERM stops every service cleanly, also as PID 1; run with --init (or compose's init: true)
# so a zombie never lingers
STOPSIGNAL SIGTERM
HEALTHCHECK --interval=15s --timeout=10s --start-period=60s --retries=3 \
    CMD ["/opt/aislesight/bin/python", "/opt/aislesight/healthcheck.py"]
ENTRYPOINT ["aislesight"]
CMD ["--help"]
