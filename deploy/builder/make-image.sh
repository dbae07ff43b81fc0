#!/usr/bin/env bash
# Makes the builder base image for the Dockerfile's build stage on a machine that cannot pull
# images: a minimal Debian bookworm root filesystem from Debian's packages (debootstrap) with a
# C toolchain, plus the host's own Rust toolchain copied in, imported as a local image.
#
#   deploy/builder/make-image.sh [IMAGE]       # default IMAGE: skate-builder:bookworm
#   docker build --build-arg BUILDER_IMAGE=skate-builder:bookworm -t skate:local .
#
# On a machine that can pull, skip this: the Dockerfile's default build stage is the official
# `rust:<version>-bookworm` image. Needs root, debootstrap, docker and rustc on PATH.
set -euo pipefail
IMAGE=${1:-skate-builder:bookworm}
MIRROR=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
if docker image inspect "$IMAGE" >/dev/null 2>&1; then
    echo "builder image $IMAGE already exists"
    exit 0
fi
command -v debootstrap >/dev/null || { echo "debootstrap missing: apt-get install -y debootstrap" >&2; exit 1; }
SYSROOT=$(rustc --print sysroot)
ROOT=$(mktemp -d /tmp/skate-builder.XXXXXX)
trap 'rm -rf "$ROOT"' EXIT
echo "debootstrap bookworm into $ROOT ..."
debootstrap --variant=minbase --include=gcc,libc6-dev,ca-certificates bookworm "$ROOT" "$MIRROR" \
    >"$ROOT.log" 2>&1 || { tail -20 "$ROOT.log" >&2; exit 1; }
rm -f "$ROOT.log"
# The toolchain without its documentation (share/ is 800 MB of docs).
mkdir -p "$ROOT/usr/local/rust"
for d in bin lib libexec etc; do
    [ -e "$SYSROOT/$d" ] && cp -a "$SYSROOT/$d" "$ROOT/usr/local/rust/"
done
# The host's trust store, so that cargo inside the build reaches crates.io through whatever TLS
# proxy the host trusts.
cp /etc/ssl/certs/ca-certificates.crt "$ROOT/etc/ssl/certs/ca-certificates.crt"
rm -rf "$ROOT/var/cache/apt/archives/"*.deb "$ROOT/usr/share/doc" "$ROOT/usr/share/man"
echo "importing $IMAGE ..."
tar -C "$ROOT" -c . | docker import \
    -c 'ENV PATH=/usr/local/rust/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
    -c 'ENV CARGO_HOME=/usr/local/cargo' \
    - "$IMAGE"
docker run --rm "$IMAGE" sh -c 'rustc --version && cargo --version && cc --version | head -1'
