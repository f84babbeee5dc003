# A second site: a router and its workers. The workers connect to the router on their own
# network; the router connects on to the master of site A over TLS with the worker credentials
# and checks its own workers' (deploy/zenoh/router-site-b.json5 and worker-locked.json5 hold
# the password; the CA and credentials.txt are under /etc/evo on this host).
# Start with two workers:  docker compose -f deploy/docker-compose.site-b.yml up --scale worker=2
x-evo: &evo
  image: evo-iupg:local  # deploy/build-image.sh
  build:
    context: ..
    dockerfile: deploy/Dockerfile
    args: {BASE: "${EVO_BASE:-python:3.11-slim}"}
  init: true  # a real PID 1: stop signals reach the command
  volumes: ["/etc/evo:/etc/evo:ro", "./zenoh:/opt/zenoh:ro"]
  restart: on-failure
services:
  router:
    <<: *evo
    command: evo-router --listen tcp/0.0.0.0:7448 --connect tls/master.example.org:7447 --zenoh-config /opt/zenoh/router-site-b.json5
  worker:
    <<: *evo
    command: evo-worker --run-id demo --connect tcp/router:7448 --zenoh-config /opt/zenoh/worker-locked.json5
    depends_on: [router]
    # SIGTERM: the worker tells the master it leaves (at most 2 s) and hands in what it finished
    stop_grace_period: 10s
