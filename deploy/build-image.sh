#!/usr/bin/env bash
# Build the evo image (deploy/Dockerfile) with no network inside the build.
#
#   deploy/build-image.sh [TAG]        (default evo-iupg:local, the name the compose files use)
#
# 1. The base: $EVO_BASE if set; else python:3.11-slim when the daemon has it or can pull
#    it; else evo-base:local, made once from Debian's packages with debootstrap (about two
#    minutes; for a site that cannot reach a registry). EVO_BASE=evo-base:local forces it.
# 2. The wheelhouse deploy/wheels: every dependency of the project (and its build
#    requirements) as wheels, made on this host with $PYTHON (default python3, which must be
#    the base's Python version), again only when pyproject.toml or that version changed.
# 3. docker build --network none: the image installs from the wheelhouse into a venv.
#
# Needs Docker: when it is missing and this runs as root on Debian, Debian's docker.io and
# docker-compose are installed and dockerd started (no bridge, no iptables) for the build.
set -euo pipefail
shopt -s inherit_errexit
cd "$(dirname "$0")/.."
. deploy/docker-env.sh

TAG="${1:-evo-iupg:local}"
PYTHON="${PYTHON:-python3}"
WHEELS=deploy/wheels
SUITE="${EVO_DEBIAN_SUITE:-bookworm}"  # its python3 is 3.11, as python:3.11-slim's

local_base() {  # evo-base:local: a Debian root file system with python3 and its venv module
    evo_need_packages debootstrap:debootstrap
    local rootfs log
    rootfs="$(mktemp -d /tmp/evo-rootfs.XXXXXX)"
    log="$(mktemp /tmp/evo-debootstrap.XXXXXX)"
    evo_say "making evo-base:local with debootstrap ($SUITE; log: $log)"
    debootstrap --variant=minbase --include=python3,python3-venv,ca-certificates \
        "$SUITE" "$rootfs" >"$log" 2>&1 \
        || { rm -rf "$rootfs"; evo_die "debootstrap failed: $(tail -n 1 "$log") (log: $log)"; }
    rm -rf "$rootfs"/var/cache/apt/archives/*.deb "$rootfs"/var/lib/apt/lists/*
    tar -C "$rootfs" -c . | docker import - evo-base:local >/dev/null
    rm -rf "$rootfs" "$log"
}

choose_base() {
    if [ -n "${EVO_BASE:-}" ]; then
        if ! docker image inspect "$EVO_BASE" >/dev/null 2>&1; then
            if [ "$EVO_BASE" = evo-base:local ]; then
                local_base
            else
                docker pull -q "$EVO_BASE" >/dev/null || evo_die "cannot pull base $EVO_BASE"
            fi
        fi
        echo "$EVO_BASE"
    elif docker image inspect python:3.11-slim >/dev/null 2>&1 \
        || docker pull -q python:3.11-slim >/dev/null 2>&1; then
        echo python:3.11-slim
    else
        evo_say "python:3.11-slim cannot be pulled here: using a local Debian base"
        docker image inspect evo-base:local >/dev/null 2>&1 || local_base
        echo evo-base:local
    fi
}

wheelhouse() {  # wheelhouse BASE_PYTHON_VERSION
    local have stamp
    have="$("$PYTHON" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
    [ "$have" = "$1" ] || evo_die "the base image has Python $1 and $PYTHON is $have: \
wheels must match it (PYTHON=python$1 $0)"
    stamp="python $have $(sha256sum pyproject.toml | cut -c1-16)"
    if [ "$(cat "$WHEELS/.stamp" 2>/dev/null)" = "$stamp" ] && ls "$WHEELS"/*.whl >/dev/null 2>&1
    then
        return 0
    fi
    evo_say "making the wheelhouse $WHEELS with $PYTHON (pip wheel)"
    rm -f "$WHEELS"/*.whl "$WHEELS/.stamp"
    local log
    log="$(mktemp /tmp/evo-wheels.XXXXXX)"
    {
        "$PYTHON" -m pip wheel -q . -w "$WHEELS" \
            && "$PYTHON" -m pip wheel -q "setuptools>=68" wheel -w "$WHEELS"
    } >"$log" 2>&1 || evo_die "pip wheel failed: $(tail -n 1 "$log") (log: $log)"
    rm -f "$log" "$WHEELS"/evo_iupg-*.whl  # the project itself is built from its source
    echo "$stamp" >"$WHEELS/.stamp"
}

trap evo_stop_dockerd EXIT
evo_need_docker
BASE="$(choose_base)"
BASE_PYTHON="$(docker run --rm --network none "$BASE" python3 -c \
    'import sys; print("%d.%d" % sys.version_info[:2])')"
wheelhouse "$BASE_PYTHON"
evo_say "building $TAG on $BASE (docker build --network none)"
log="$(mktemp /tmp/evo-build.XXXXXX)"
DOCKER_BUILDKIT=0 docker build --network none --build-arg "BASE=$BASE" -t "$TAG" \
    -f deploy/Dockerfile . >"$log" 2>&1 \
    || evo_die "docker build failed: $(grep -v '^ ---> ' "$log" | tail -n 1) (log: $log)"
rm -f "$log"
evo_say "built $TAG"
