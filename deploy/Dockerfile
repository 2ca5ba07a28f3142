# One image for every role: `doomfleet learner`, `doomfleet actor`, `doomfleet serve`, ...
#
#   podman build -f deploy/Dockerfile -t doomfleet .        (or docker build; from the checkout's root)
#
# What a build needs from the machine it runs on is passed in here, never committed:
#   --build-arg BASE=...              a slim Python 3.11 image (default python:3.11-slim-bookworm)
#   --build-arg PIP_INDEX_URL=...     a package index (a mirror), PIP_TRUSTED_HOST for a plain-HTTP one
#   --build-arg PIP_EXTRA_INDEX_URL=https://download.pytorch.org/whl/cpu   torch's CPU build (without
#                                     it, and without a wheel below, PyPI's torch brings CUDA: GBs)
#   deploy/wheels/*.whl               local wheels (torch's CPU build, say), found before the index
#   --build-arg PIP_CERT=/wheels/ca.pem  a CA certificate for the index, put in deploy/wheels/
ARG BASE=python:3.11-slim-bookworm
FROM ${BASE}

ARG TORCH=torch==2.13.0
ARG PIP_INDEX_URL=https://pypi.org/simple
ARG PIP_EXTRA_INDEX_URL
ARG PIP_TRUSTED_HOST
ARG PIP_CERT

# One torch (OpenMP) thread per process unless told otherwise (the learner: --run.torch_threads).
# (PIP_BREAK_SYSTEM_PACKAGES: a base made from Debian's packages installs into its system
# Python; the image is that Python's only user)
ENV PYTHONUNBUFFERED=1 \
    PIP_BREAK_SYSTEM_PACKAGES=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    OMP_NUM_THREADS=1 \
    MKL_NUM_THREADS=1

# /runs and /keys owned by that user, so a new named volume there (compose) is writable by it
RUN useradd --create-home --uid 10001 --shell /usr/sbin/nologin doomfleet \
    && mkdir -p /runs /keys && chown 10001:10001 /runs /keys

WORKDIR /opt/doomfleet
COPY deploy/wheels/ /wheels/
COPY pyproject.toml README.md ./
COPY protos/ protos/
COPY common/ common/
COPY actor/ actor/
COPY learner/ learner/
COPY serving/ serving/
COPY doomfleet/ doomfleet/
COPY doomfleet_client/ doomfleet_client/
COPY configs/ configs/
# Pinned where it matters: torch by the TORCH argument, the rest by pyproject.toml's ranges.
# hadolint ignore=DL3013
RUN python3 -m pip install --no-cache-dir --find-links /wheels "${TORCH}" \
    && python3 -m pip install --no-cache-dir --find-links /wheels . \
    && rm -rf /wheels

USER 10001
# ViZDoom writes _vizdoom.ini and _vizdoom/ into its working directory and crashes when it cannot:
# this one stays writable (mount a volume or emptyDir here under a read-only root filesystem).
WORKDIR /home/doomfleet/work
VOLUME ["/runs", "/keys"]
EXPOSE 5555 5556 5557 5558 9100
ENTRYPOINT ["doomfleet"]
CMD ["--help"]
