#!/usr/bin/env bash
# The compose stack, run for real: deploy/docker-compose.yml on this host's network
# (deploy/docker-compose.loopback.yml: host networking, every endpoint on 127.0.0.1), its
# master and workers in containers of the image deploy/build-image.sh builds offline.
#
#   deploy/smoke.sh            (under a minute with the image built; docs/deploy.md)
#
# 1. The real file (service names, the compose network) is checked with `compose config`.
# 2. Run smoke-a: a master and `--scale worker=3` complete a tiny quadruped run; the three
#    workers share one hostname (and often one pid, under init: true) and are still three.
# 3. Run smoke-b: one worker container is SIGKILLed mid-run (docker kill): the master says it
#    is gone and its job goes out again. Then the master container is stopped mid-run
#    (SIGTERM: checkpoint and summary, exit 143) and brought back with --resume on the same
#    volume, as docs/deploy.md shows: the run completes, its evaluations numbered 1..N once
#    each, the ones before the stop unchanged. The summaries are read from the volume.
#
# Needs root where Docker is not running yet: Debian's docker.io and docker-compose are
# installed if missing, and dockerd is started without a bridge or iptables rules (nothing of
# the machine's network changes) and stopped again at the end. No traffic leaves the machine.
set -euo pipefail
shopt -s inherit_errexit
cd "$(dirname "$0")/.."
. deploy/docker-env.sh

PROJECT=evosmoke
IMAGE=evo-iupg:local
VOLUME="${PROJECT}_runs"
WORK="$(mktemp -d /tmp/evo-smoke.XXXXXX)"
T0=$SECONDS

say() { echo "smoke [$((SECONDS - T0)) s]: $*" >&2; }
fail() { say "FAILED: $*"; exit 1; }

compose() {  # the real file (less its published port: host networking has none) + loopback
    "${EVO_COMPOSE[@]}" --project-directory deploy -p "$PROJECT" \
        -f "$WORK/docker-compose.yml" -f deploy/docker-compose.loopback.yml "$@"
}

cleanup() {
    local rc=$?
    if [ "$rc" != 0 ] && [ -n "${EVO_COMPOSE:-}" ] && docker info >/dev/null 2>&1; then
        compose logs --no-color >"$WORK.log" 2>&1 || true
        say "the containers' logs: $WORK.log"
    fi
    [ -z "${EVO_COMPOSE:-}" ] || compose down -v --remove-orphans >/dev/null 2>&1 || true
    rm -rf "$WORK"
    evo_stop_dockerd
}
trap cleanup EXIT

container() {  # container SERVICE [N]: the id of the service's Nth container
    docker ps -aq --filter "label=com.docker.compose.project=$PROJECT" \
        --filter "label=com.docker.compose.service=$1" \
        --filter "label=com.docker.compose.container-number=${2:-1}"
}

evaluations() {  # evaluations RUN: the evaluations in the master's event log so far
    docker exec "$(container master)" sh -c \
        "grep -c '\"type\":\"evaluation\"' /runs/$1/events.jsonl 2>/dev/null || true"
}

wait_for() {  # wait_for SECONDS WHAT COMMAND...: until COMMAND succeeds
    local until=$((SECONDS + $1)) what=$2
    shift 2
    until "$@"; do
        [ "$SECONDS" -lt "$until" ] || fail "waited too long for $what"
        sleep 0.5
    done
}

at_least() { local n; n="$(evaluations "$1")"; [ "${n:-0}" -ge "$2" ]; }
said() { docker logs "$1" 2>&1 | grep -F -- "$2" >/dev/null; }  # no -q: no SIGPIPE
exited() { [ "$(docker inspect -f '{{.State.Status}}' "$1")" = exited ]; }
exit_code() { docker inspect -f '{{.State.ExitCode}}' "$1"; }

copy_run() {  # copy_run RUN DEST: the run directory, read from the volume
    mkdir -p "$2"
    docker run --rm --network none -v "$VOLUME:/runs:ro" "$IMAGE" tar -C /runs -c "$1" \
        | tar -x -C "$2"
}

check() {  # check NAME ARGS...: deploy/smoke_checks.py on copied run directories
    python3 deploy/smoke_checks.py "$@" || fail "$1: see the line above"
}

evo_need_docker
evo_compose_command
say "building the image"
deploy/build-image.sh "$IMAGE"

say "checking the real compose file"
evo_compose -f deploy/docker-compose.yml config -q
evo_compose -f deploy/docker-compose.yml config | grep -F 'tcp/master:7447' >/dev/null \
    || fail "deploy/docker-compose.yml: the workers do not connect to tcp/master:7447"
grep -c '^    ports: ' deploy/docker-compose.yml | grep -x 1 >/dev/null \
    || fail "deploy/docker-compose.yml: expected one published port line, the master's"
sed '/^    ports: /d' deploy/docker-compose.yml >"$WORK/docker-compose.yml"
compose down -v --remove-orphans >/dev/null 2>&1 || true  # what a killed smoke test left
EVO_PORT="$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
export EVO_PORT
export EVO_THRESHOLDS=0.9,0.9,0.9  # never met: each run ends at its evaluation budget

# ---------------------------------------------------------------- smoke-a: a complete run
export EVO_RUN_ID=smoke-a EVO_EVALUATIONS=60
say "run $EVO_RUN_ID: a master and 3 workers (tcp/127.0.0.1:$EVO_PORT)"
compose up -d --no-build --scale worker=3 >"$WORK/up.log" 2>&1 \
    || fail "compose up: $(tail -n 1 "$WORK/up.log")"
MASTER="$(container master)"
wait_for 300 "run $EVO_RUN_ID to end" exited "$MASTER"
[ "$(exit_code "$MASTER")" = 0 ] || fail "the master of $EVO_RUN_ID exited $(exit_code "$MASTER")"
for n in 1 2 3; do
    w="$(container worker $n)"
    wait_for 60 "worker $n to leave" exited "$w"
    [ "$(exit_code "$w")" = 0 ] || fail "worker $n exited $(exit_code "$w")"
    said "$w" "joined run $EVO_RUN_ID (task quadruped" || fail "worker $n's log names no run"
done
said "$MASTER" "/runs/$EVO_RUN_ID: success=" || fail "the master's log names no run directory"
copy_run "$EVO_RUN_ID" "$WORK/a"
check complete "$WORK/a/$EVO_RUN_ID" "$EVO_EVALUATIONS" 3

# ------------------------------------------- smoke-b: a worker killed, the master resumed
export EVO_RUN_ID=smoke-b EVO_EVALUATIONS=600  # time to stop the master before its end
say "run $EVO_RUN_ID: a master and 3 workers"
compose up -d --no-build --scale worker=3 >"$WORK/up.log" 2>&1 \
    || fail "compose up: $(tail -n 1 "$WORK/up.log")"
MASTER="$(container master)"
VICTIM="$(container worker 2)"
[ "$(docker inspect -f '{{.Config.StopTimeout}}' "$MASTER")" = 120 ] \
    || fail "the master's container does not have the file's stop_grace_period (2 minutes)"
wait_for 300 "40 evaluations" at_least "$EVO_RUN_ID" 40
VICTIM_ID="$(docker logs "$VICTIM" 2>&1 | sed -n 's/.*worker \(.*\) joined run.*/\1/p')"
[ -n "$VICTIM_ID" ] || fail "worker 2 said no id"
say "docker kill worker 2 ($VICTIM_ID) at $(evaluations "$EVO_RUN_ID") evaluations"
docker kill "$VICTIM" >/dev/null
wait_for 60 "the master to see worker $VICTIM_ID gone" \
    said "$MASTER" "worker $VICTIM_ID is gone; its"
wait_for 300 "110 evaluations" at_least "$EVO_RUN_ID" 110
say "stopping the master (SIGTERM) at $(evaluations "$EVO_RUN_ID") evaluations"
STOP0=$SECONDS
compose stop master >"$WORK/stop.log" 2>&1 || fail "compose stop: $(tail -n 1 "$WORK/stop.log")"
STOP_S=$((SECONDS - STOP0))
[ "$(exit_code "$MASTER")" = 143 ] || fail "the stopped master exited $(exit_code "$MASTER"), not 143"
copy_run "$EVO_RUN_ID" "$WORK/stopped"
check stopped "$WORK/stopped/$EVO_RUN_ID" "$EVO_EVALUATIONS" "$VICTIM_ID"
say "resuming the master (--resume /runs/$EVO_RUN_ID; SIGTERM took $STOP_S s)"
timeout 600 "${EVO_COMPOSE[@]}" --project-directory deploy -p "$PROJECT" \
    -f "$WORK/docker-compose.yml" -f deploy/docker-compose.loopback.yml \
    run --rm -T --service-ports --use-aliases master evo-master quadruped --run-id "$EVO_RUN_ID" --listen "tcp/127.0.0.1:$EVO_PORT" \
    --resume "/runs/$EVO_RUN_ID" >"$WORK/resume.log" 2>&1 \
    || fail "the resumed master failed: $(tail -n 1 "$WORK/resume.log")"
grep -F "/runs/$EVO_RUN_ID: success=" "$WORK/resume.log" >/dev/null || fail "the resumed master said no result"
for n in 1 3; do
    w="$(container worker $n)"
    wait_for 60 "worker $n to leave" exited "$w"
    [ "$(exit_code "$w")" = 0 ] || fail "worker $n exited $(exit_code "$w")"
done
copy_run "$EVO_RUN_ID" "$WORK/final"
check resumed "$WORK/stopped/$EVO_RUN_ID" "$WORK/final/$EVO_RUN_ID" "$EVO_EVALUATIONS"
compose down -v >/dev/null 2>&1
say "passed"
