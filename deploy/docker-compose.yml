# A master and N workers of one image. The master is a Zenoh peer listening on 7447; workers
# are clients connecting to it by its service name: no router is needed (docs/deploy.md).
# Build (also offline: a wheelhouse and, where python:3.11-slim cannot be pulled, a base made
# from Debian's packages):   deploy/build-image.sh
# Start with three workers:  docker compose -f deploy/docker-compose.yml up --scale worker=3
# Resume the run in the runs volume after the master was stopped (docs/deploy.md):
#   docker compose -f deploy/docker-compose.yml run --rm --service-ports --use-aliases master \
#     evo-master quadruped --run-id demo --listen tcp/0.0.0.0:7447 --resume /runs/demo
# deploy/docker-compose.loopback.yml is this file on one host's network (tests, deploy/smoke.sh).
x-evo: &evo
  image: evo-iupg:local
  build:
    context: ..
    dockerfile: deploy/Dockerfile
    args: {BASE: "${EVO_BASE:-python:3.11-slim}"}
  init: true  # a real PID 1: stop signals reach the command
services:
  master:
    <<: *evo
    command: evo-master quadruped --run-id demo --listen tcp/0.0.0.0:7447 --preset small --out /runs/demo
    volumes: ["runs:/runs"]
    ports: ["7447:7447"]
    # docker compose stop sends SIGTERM, on which the master writes its checkpoint, summary
    # and best genome before it exits (143); SIGKILL comes only after this long
    stop_grace_period: 2m
  worker:
    <<: *evo
    command: evo-worker --run-id demo --connect tcp/master:7447
    depends_on: [master]
    restart: on-failure
    # SIGTERM: the worker tells the master it leaves (at most 2 s) and hands in what it finished
    stop_grace_period: 10s
volumes:
  runs: {}
