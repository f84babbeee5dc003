# A master and three workers. The master is a Zenoh peer listening on 7447; workers are clients
# connecting to it by service name: no router is needed (docs/deploy.md).
# Start:   docker compose -f deploy/docker-compose.yml up --build
# Resume (the run directory /runs/demo is in the runs volume; docs/deploy.md):
#   docker compose -f deploy/docker-compose.yml run --rm --service-ports --use-aliases master \
#     evo-master quadruped --run-id demo --listen tcp/0.0.0.0:7447 --resume /runs/demo
services:
  master:
    build: {context: .., dockerfile: deploy/Dockerfile}
    init: true  # a real PID 1: stop signals reach the command
    command: evo-master quadruped --run-id demo --listen tcp/0.0.0.0:7447 --preset small --out /runs/demo
    volumes: ["runs:/runs"]
    ports: ["7447:7447"]
  worker1:
    build: {context: .., dockerfile: deploy/Dockerfile}
    init: true  # a real PID 1: stop signals reach the command
    command: evo-worker --run-id demo --connect tcp/master:7447
    depends_on: [master]
    restart: on-failure
  worker2:
    build: {context: .., dockerfile: deploy/Dockerfile}
    init: true  # a real PID 1: stop signals reach the command
    command: evo-worker --run-id demo --connect tcp/master:7447
    depends_on: [master]
    restart: on-failure
  worker3:
    build: {context: .., dockerfile: deploy/Dockerfile}
    init: true  # a real PID 1: stop signals reach the command
    command: evo-worker --run-id demo --connect tcp/master:7447
    depends_on: [master]
    restart: on-failure
volumes:
  runs: {}
