# One image for master and workers: evo-master / evo-worker are chosen by the compose command.
FROM python:3.11-slim
WORKDIR /opt/evo
COPY pyproject.toml README.md ./
COPY common ./common
COPY master ./master
COPY worker ./worker
# /runs belongs to evo: a new named volume mounted there takes the image's owner
RUN pip install --no-cache-dir . && useradd --create-home evo \
    && mkdir /runs && chown evo:evo /runs
USER evo
WORKDIR /home/evo
