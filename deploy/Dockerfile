# One image for master and workers: evo-master / evo-worker are chosen by the compose command.
# BASE: any image with python3 (>= 3.11) and its venv module; deploy/build-image.sh makes
# evo-base:local from Debian's packages where registry images cannot be pulled.
# deploy/wheels: a wheelhouse of the dependencies (deploy/build-image.sh makes it with pip
# wheel); when it holds wheels nothing is fetched (docker build --network none works), and when
# it is empty pip installs from the package index.
ARG BASE=python:3.11-slim
FROM ${BASE}
# a venv: Debian's own python3 refuses system-wide pip installs. /runs belongs to evo, so a
# new named volume mounted there takes the image's owner and is writable
RUN python3 -m venv /opt/evo/venv && useradd --create-home evo \
    && mkdir /runs && chown evo:evo /runs
ENV PATH=/opt/evo/venv/bin:$PATH PIP_DISABLE_PIP_VERSION_CHECK=1 PYTHONUNBUFFERED=1
COPY deploy/wheels /opt/evo/wheels
# the dependencies first, in their own layer: a change to the source reuses it
RUN if ls /opt/evo/wheels/*.whl >/dev/null 2>&1; then \
        pip install --no-cache-dir --no-index /opt/evo/wheels/*.whl; fi
WORKDIR /opt/evo/src
COPY pyproject.toml README.md ./
COPY common ./common
COPY master ./master
COPY worker ./worker
RUN if ls /opt/evo/wheels/*.whl >/dev/null 2>&1; then \
        set -- --no-index --find-links /opt/evo/wheels; fi \
    && pip install --no-cache-dir "$@" . && evo-worker --help >/dev/null
USER evo
WORKDIR /home/evo
