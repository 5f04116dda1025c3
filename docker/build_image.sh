#!/usr/bin/env bash
# Build the RISoUAV image without a Docker engine or a registry (see shared ENVIRONMENT notes):
# buildah with chroot isolation on a debootstrapped Debian bookworm base tagged
# debian:bookworm-slim. Installs podman, buildah and debootstrap from Debian when missing.
# Usage: docker/build_image.sh [TAG]   (default risouav:latest)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
TAG="${1:-risouav:latest}"
STEP="start"
trap 'echo "build_image: FAILED at step '"'"'$STEP'"'"'" >&2' ERR

STEP="install podman, buildah, debootstrap"
if ! command -v buildah >/dev/null || ! command -v podman >/dev/null || \
   ! command -v debootstrap >/dev/null; then
    [ "$(id -u)" = 0 ] || { echo "build_image: run as root to install buildah/podman" >&2; false; }
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq buildah podman debootstrap >/dev/null
fi

STEP="base image debian:bookworm-slim"
if ! podman image exists docker.io/library/debian:bookworm-slim; then
    rootfs="$(mktemp -d /tmp/risouav-rootfs.XXXXXX)"
    debootstrap --variant=minbase bookworm "$rootfs" http://deb.debian.org/debian >/dev/null
    tar -C "$rootfs" -c . | podman import - docker.io/library/debian:bookworm-slim >/dev/null
    rm -rf "$rootfs"
fi

STEP="buildah bud"
ca_args=()
# Behind a TLS-intercepting proxy, hand the host's CA bundle to pip inside the build.
# (the host's own trust store is what its pip trusts: pip.conf / PIP_CERT / the system bundle)
cert="${PIP_CERT:-$(python3 -m pip config get global.cert 2>/dev/null || true)}"
cert="${cert:-${SSL_CERT_FILE:-/etc/ssl/certs/ca-certificates.crt}}"
if [ -n "$cert" ] && [ -f "$cert" ]; then
    ca_args=(-v "$cert:/run/host-ca.crt:ro" --build-arg PIP_CERT=/run/host-ca.crt)
fi
cd "$ROOT"
buildah bud --isolation chroot --layers --pull=never "${ca_args[@]}" -f docker/Dockerfile -t "$TAG" . \
    > /tmp/risouav-image-build.log 2>&1 || { tail -30 /tmp/risouav-image-build.log; false; }
echo "build_image: built $TAG ($(podman image inspect --format '{{.Size}}' "$TAG") bytes)"
