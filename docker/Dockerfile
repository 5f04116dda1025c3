# The RISoUAV workspace on debian:bookworm-slim, built with the same pinned bootstrap as the
# README. Build from the repository root:
#   docker build -f docker/Dockerfile -t risouav .
#   (here: buildah bud --isolation chroot --pull=never -f docker/Dockerfile -t risouav .)
FROM debian:bookworm-slim

ENV DEBIAN_FRONTEND=noninteractive LANG=C.UTF-8 PYTHONUNBUFFERED=1
RUN apt-get update \
    && apt-get install -y --no-install-recommends \
        python3 python3-venv python3-dev cmake make gcc g++ ca-certificates iproute2 procps \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/risouav
# Behind a TLS-intercepting proxy, pass its CA bundle: mount it and set PIP_CERT to its path
# (e.g. buildah bud -v /etc/ssl/certs/ca-certificates.crt:/run/host-ca.crt:ro
#  --build-arg PIP_CERT=/run/host-ca.crt). Without it pip uses its own CA bundle.
ARG PIP_CERT=
# Dependencies first: this layer is reused until the pins change.
COPY ros2_ws/requirements.txt ros2_ws/bootstrap.sh ros2_ws/fixup_cmake.py ros2_ws/env.sh ros2_ws/
# (the installers' download caches are dropped in the same layer: the image needs the venv only)
RUN if [ -z "$PIP_CERT" ]; then unset PIP_CERT; fi; ros2_ws/bootstrap.sh --deps-only \
    && rm -rf /root/.cache/uv /root/.cache/pip

COPY src src
COPY maps maps
COPY docker/entrypoint.sh docker/entrypoint.sh
RUN ros2_ws/bootstrap.sh

ENTRYPOINT ["/opt/risouav/docker/entrypoint.sh"]
CMD ["risouav_sim"]
