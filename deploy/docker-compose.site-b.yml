# A second site: a router and two workers. The workers connect to the router on their own
# network; the router connects on to the master of site A over TLS with the worker credentials
# and checks its own workers' (deploy/zenoh/router-site-b.json5 and worker-locked.json5 hold
# the password; the CA and credentials.txt are under /etc/evo on this host).
# Start:   docker compose -f deploy/docker-compose.site-b.yml up --build
services:
  router:
    build: {context: .., dockerfile: deploy/Dockerfile}
    init: true  # a real PID 1: stop signals reach the command
    command: evo-router --listen tcp/0.0.0.0:7448 --connect tls/master.example.org:7447 --zenoh-config /opt/zenoh/router-site-b.json5
    volumes: ["/etc/evo:/etc/evo:ro", "./zenoh:/opt/zenoh:ro"]
    restart: on-failure
  worker1:
    build: {context: .., dockerfile: deploy/Dockerfile}
    init: true  # a real PID 1: stop signals reach the command
    command: evo-worker --run-id demo --connect tcp/router:7448 --zenoh-config /opt/zenoh/worker-locked.json5
    volumes: ["/etc/evo:/etc/evo:ro", "./zenoh:/opt/zenoh:ro"]
    depends_on: [router]
    restart: on-failure
  worker2:
    build: {context: .., dockerfile: deploy/Dockerfile}
    init: true  # a real PID 1: stop signals reach the command
    command: evo-worker --run-id demo --connect tcp/router:7448 --zenoh-config /opt/zenoh/worker-locked.json5
    volumes: ["/etc/evo:/etc/evo:ro", "./zenoh:/opt/zenoh:ro"]
    depends_on: [router]
    restart: on-failure
