# One image for every role: `doomfleet learner`, `doomfleet actor`, `doomfleet serve`, ...
#
#   podman build -f deploy/Dockerfile -t localhost/doomfleet:0.1.0 .  (or docker build; from the checkout's root)
#
# RUN --mount needs BuildKit: podman and buildah have it, docker 23 and later use it by default,
# an older docker (and docker-compose 1.29's builds) needs DOCKER_BUILDKIT=1.
#
# What a build needs from the machine it runs on is passed in here, never committed:
#   --build-arg BASE=...              a slim Python 3.11 image (default python:3.11-slim-bookworm)
#   --build-arg PIP_INDEX_URL=...     a package index (a mirror), PIP_TRUSTED_HOST for a plain-HTTP one
#   --build-arg PIP_EXTRA_INDEX_URL=https://download.pytorch.org/whl/cpu   torch's CPU build (without
#                                     it, and without a wheel below, PyPI's torch brings CUDA: GBs)
#   deploy/wheels/*.whl               local wheels (torch's CPU build, say), found before the index
#   --build-arg PIP_CERT=/wheels/ca.pem  a CA certificate for the index, put in deploy/wheels/
#   --build-arg TORCH_BUILD=cuda      the image for a GPU learner: torch's CUDA build from the index
#                                     (PyPI's own torch for x86_64, with its CUDA libraries: about
#                                     5 GB more), never a CPU wheel from deploy/wheels/; the build
#                                     fails if the torch it installed has no CUDA. Run it with the
#                                     NVIDIA container toolkit (`podman run --device nvidia.com/gpu=all`,
#                                     `docker run --gpus all`, or Kubernetes' nvidia.com/gpu: k8s/overlays/gpu).
ARG BASE=python:3.11-slim-bookworm
# checkov:skip=CKV_DOCKER_7: the base is a build argument; pass a tag or digest of your own (BASE=...@sha256:...)
# checkov:skip=CKV_DOCKER_2: one image for every role; health is HTTP on a port each role picks (the learner's --service.metrics_port, an actor's --health-port), which compose's healthchecks and the manifests' probes ask
FROM ${BASE}

ARG PIP_INDEX_URL=https://pypi.org/simple
ARG PIP_EXTRA_INDEX_URL
ARG PIP_TRUSTED_HOST
ARG PIP_CERT
ARG TORCH_BUILD=cpu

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

# Layers from the slowest-changing up, so that a change to the source rebuilds only the last
# small ones (seconds with a warm cache): torch, then the other dependencies (read from
# pyproject.toml, without the project), then the source, installed without its dependencies.
# deploy/wheels/ (local wheels, a CA file) is mounted for each pip call, never copied into a
# layer. TORCH_BUILD=cuda takes torch from the index alone (a CPU wheel in /wheels would satisfy
# the same version) and checks that it has CUDA. (The GPU itself is the runtime's to give:
# Kubernetes' device plugin and `--gpus` set NVIDIA_VISIBLE_DEVICES.)
ARG TORCH=torch==2.13.0
# hadolint ignore=DL3013
RUN --mount=type=bind,source=deploy/wheels,target=/wheels \
    case "${TORCH_BUILD}" in \
      cpu) python3 -m pip install --no-cache-dir --find-links /wheels "${TORCH}" ;; \
      cuda) python3 -m pip install --no-cache-dir "${TORCH}" \
            && python3 -c "import sys, torch; sys.exit(0 if torch.version.cuda else 'this torch has no CUDA: give TORCH a CUDA build')" ;; \
      *) echo "TORCH_BUILD must be cpu or cuda, not '${TORCH_BUILD}'" >&2; exit 2 ;; \
    esac

# Pinned where it matters: torch by the TORCH argument (above), the rest by pyproject.toml's ranges.
COPY pyproject.toml ./
# hadolint ignore=DL3013
RUN --mount=type=bind,source=deploy/wheels,target=/wheels \
    python3 -c "import tomllib; print('\\n'.join(tomllib.load(open('pyproject.toml', 'rb'))['project']['dependencies']))" \
      > /tmp/requirements.txt \
    && python3 -m pip install --no-cache-dir --find-links /wheels -r /tmp/requirements.txt "${TORCH}" \
         "setuptools>=64" wheel \
    && rm /tmp/requirements.txt

COPY README.md ./
COPY protos/ protos/
COPY common/ common/
COPY actor/ actor/
COPY learner/ learner/
COPY serving/ serving/
COPY doomfleet/ doomfleet/
COPY doomfleet_client/ doomfleet_client/
COPY configs/ configs/
# (setuptools from the layer above: no build environment fetched from the index for a rebuild)
RUN --mount=type=bind,source=deploy/wheels,target=/wheels \
    python3 -m pip install --no-cache-dir --no-deps --no-build-isolation . \
    && rm -rf build ./*.egg-info

USER 10001
# ViZDoom writes _vizdoom.ini and _vizdoom/ into its working directory and crashes when it cannot:
# this one stays writable (mount a volume or emptyDir here under a read-only root filesystem).
WORKDIR /home/doomfleet/work
# (no VOLUME: compose names its volumes and Kubernetes mounts its own; an anonymous volume per
# container would outlive every `run --rm`-less container)
EXPOSE 5555 5556 5557 5558 9100
ENTRYPOINT ["doomfleet"]
CMD ["--help"]
