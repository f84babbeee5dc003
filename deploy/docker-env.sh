# Sourced by build-image.sh and smoke.sh: a Docker engine to talk to, on this machine only.
#
# evo_need_docker: waits until no other of these scripts uses Docker here (a lock), installs
#   Debian's docker.io and docker-compose when they are missing and apt-get can install them
#   (evo_need_packages: debootstrap, for a local base image, likewise), and, when no daemon
#   answers, starts dockerd with no bridge, no iptables rules, no forwarding or masquerading
#   (nothing of the machine's network changes; containers use host networking).
# evo_stop_dockerd: stops the dockerd evo_need_docker started, by its pid (none: nothing);
#   a script that calls evo_need_docker calls this from its EXIT trap.
# evo_compose: docker compose v2 when the CLI has it, else Debian's docker-compose (v1);
#   evo_compose_command puts that program in the array EVO_COMPOSE.

EVO_DOCKERD_PID=""

evo_say() { echo "evo-deploy: $*" >&2; }
evo_die() { evo_say "$*"; exit 1; }

evo_install() {  # evo_install PACKAGE... (Debian's packages, as root)
    [ "$#" -gt 0 ] || return 0
    command -v apt-get >/dev/null && [ "$(id -u)" = 0 ] \
        || evo_die "missing $*: install them (Debian: apt-get install $*)"
    evo_say "installing $* (apt-get)"
    local log
    log="$(mktemp /tmp/evo-apt.XXXXXX)"
    {
        apt-get update -qq -o DPkg::Lock::Timeout=300
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
            -o DPkg::Lock::Timeout=300 "$@"
    } >"$log" 2>&1 || evo_die "apt-get install $* failed: $(tail -n 1 "$log") (log: $log)"
    rm -f "$log"
}

evo_need_packages() {  # evo_need_packages COMMAND:PACKAGE...
    local missing=() pair
    for pair in "$@"; do
        command -v "${pair%%:*}" >/dev/null || missing+=("${pair#*:}")
    done
    evo_install "${missing[@]}"
}

evo_stop_dockerd() {
    if [ -n "$EVO_DOCKERD_PID" ]; then
        kill "$EVO_DOCKERD_PID" 2>/dev/null || true
        local i
        for i in $(seq 100); do
            kill -0 "$EVO_DOCKERD_PID" 2>/dev/null || break
            sleep 0.1
        done
        EVO_DOCKERD_PID=""
    fi
}

evo_need_docker() {
    if [ -z "${EVO_DOCKER_LOCKED:-}" ]; then
        # one such script at a time on this machine (each may start and stop dockerd); the
        # scripts it runs inherit the lock with EVO_DOCKER_LOCKED
        exec 9>/tmp/evo-docker.lock
        flock 9
        export EVO_DOCKER_LOCKED=1
    fi
    evo_need_packages docker:docker.io dockerd:docker.io docker-compose:docker-compose
    if docker info >/dev/null 2>&1; then
        return 0
    fi
    [ "$(id -u)" = 0 ] || evo_die "no Docker daemon answers, and only root can start one here"
    local log="${TMPDIR:-/tmp}/evo-dockerd.log"
    evo_say "starting dockerd (no bridge, no iptables; log: $log)"
    dockerd --bridge=none --iptables=false --ip6tables=false --ip-forward=false \
        --ip-masq=false --pidfile /run/evo-dockerd.pid >"$log" 2>&1 &
    EVO_DOCKERD_PID=$!  # the caller's EXIT trap calls evo_stop_dockerd
    local i
    for i in $(seq 300); do
        docker info >/dev/null 2>&1 && return 0
        kill -0 "$EVO_DOCKERD_PID" 2>/dev/null \
            || evo_die "dockerd exited: $(tail -n 1 "$log") (log: $log)"
        sleep 0.1
    done
    evo_die "dockerd did not answer within 30 s (log: $log)"
}

evo_compose() {
    if docker compose version >/dev/null 2>&1; then
        docker compose "$@"
    else
        docker-compose "$@"
    fi
}

evo_compose_command() {  # sets the array EVO_COMPOSE to evo_compose's program (for timeout)
    if docker compose version >/dev/null 2>&1; then
        EVO_COMPOSE=(docker compose)
    else
        EVO_COMPOSE=(docker-compose)
    fi
}
