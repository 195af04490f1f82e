#!/usr/bin/env bash
# The Debian 12 base image deploy/Containerfile starts from (FROM
# docker.io/library/debian:12), made where no registry is reachable: a
# `debootstrap --variant=minbase bookworm` tree from Debian's package archive,
# imported into podman. The tree is kept as a tarball in the cache directory,
# so a second machine state (an emptied podman store) imports it again without
# debootstrap, and an image already in the store is used as it is.
#
#   deploy/container-base.sh            # as root; prints the image's name
#
# Environment:
#   CCR_CONTAINER_CACHE  where the tarball is kept (default ~/.cache/ccr-container)
#   CCR_DEBIAN_MIRROR    the archive debootstrap reads (default http://deb.debian.org/debian)
#   CCR_PODMAN           the podman command (default: podman)
# With a registry at hand, `podman pull docker.io/library/debian:12` does the same.
set -euo pipefail
IMAGE=docker.io/library/debian:12
CACHE=${CCR_CONTAINER_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/ccr-container}
MIRROR=${CCR_DEBIAN_MIRROR:-http://deb.debian.org/debian}
read -r -a PODMAN <<<"${CCR_PODMAN:-podman}"
TARBALL=$CACHE/debian-bookworm-minbase.tar

if "${PODMAN[@]}" image exists "$IMAGE"; then
  echo "$IMAGE"
  exit 0
fi
mkdir -p "$CACHE"
if [[ ! -s "$TARBALL" ]]; then
  command -v debootstrap >/dev/null || { echo "container-base: debootstrap not found (package debootstrap)" >&2; exit 1; }
  tree=$(mktemp -d "$CACHE/tree.XXXXXX")
  trap 'rm -rf "$tree"' EXIT
  echo "container-base: debootstrap --variant=minbase bookworm from $MIRROR" >&2
  debootstrap --variant=minbase bookworm "$tree" "$MIRROR" >"$CACHE/debootstrap.log" 2>&1 ||
    { tail -20 "$CACHE/debootstrap.log" >&2; exit 1; }
  # What an official image has and debootstrap leaves out: no apt lists or
  # downloaded packages in the image (apt-get update fetches them).
  rm -rf "$tree"/var/lib/apt/lists/* "$tree"/var/cache/apt/archives/*.deb
  tar -C "$tree" -cf "$TARBALL.part" .
  mv "$TARBALL.part" "$TARBALL"
fi
"${PODMAN[@]}" import --quiet "$TARBALL" "$IMAGE" >/dev/null
echo "$IMAGE"
