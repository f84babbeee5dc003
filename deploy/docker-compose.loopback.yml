# deploy/docker-compose.yml on one host's own network: every container in host networking,
# the master listening on loopback only, the workers connecting to it there. For a machine
# whose dockerd runs without a bridge or iptables rules (dockerd --bridge=none
# --iptables=false: nothing of its network changed), and for deploy/smoke.sh:
#   EVO_RUN_ID=r1 EVO_PORT=7447 docker compose -f deploy/docker-compose.yml \
#     -f deploy/docker-compose.loopback.yml up --scale worker=3
# Debian's docker-compose (v1) refuses a published port in host networking, which an override
# cannot take away: smoke.sh gives it deploy/docker-compose.yml less its "ports:" line.
# A tiny quadruped run (EVO_EVALUATIONS evaluations at most; EVO_THRESHOLDS its success
# thresholds) instead of the small one.
services:
  master:
    network_mode: host
    command: >-
      evo-master quadruped --run-id ${EVO_RUN_ID:-demo} --listen tcp/127.0.0.1:${EVO_PORT:-7447}
      --preset tiny --set budget.evaluations=${EVO_EVALUATIONS:-80}
      --set thresholds=${EVO_THRESHOLDS:-0.03,0.03,0.03} --out /runs/${EVO_RUN_ID:-demo}
  worker:
    network_mode: host
    command: evo-worker --run-id ${EVO_RUN_ID:-demo} --connect tcp/127.0.0.1:${EVO_PORT:-7447}
